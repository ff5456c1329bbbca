"""The generated C99 pair: :class:`~._extract.StepData` -> ``PREFIX.h`` and ``PREFIX.c`` text.

All constant data become ``static const`` arrays (exact: every double is written with
17 significant digits, so the C arrays hold the same bits as the Python ones).
"""

from __future__ import annotations

import re
from dataclasses import dataclass

import numpy as np
import scipy.linalg

from ..exceptions import ConfigurationError
from ._c_dist import API as DIST_API
from ._c_dist import HEADER_API as DIST_HEADER
from ._c_dist import MEASURE as DIST_MEASURE
from ._c_header import HEADER
from ._c_qp import QP
from ._c_step import STEP
from ._extract import RungData, StepData

#: per real type: the C type, its fabs/sqrt, the largest value, and the QP's tolerances
#: (feasibility of the dual method, linear dependence of a normal, verification floor)
REALS = {
    "double": ("double", "fabs", "sqrt", 1e150, 1e-13, 1e-20, 0.0),
    "float": ("float", "fabsf", "sqrtf", 3.0e38, 1e-5, 1e-8, 2e-4),
}

_PREFIX = re.compile(r"[A-Za-z_][A-Za-z0-9_]{0,30}\Z")


@dataclass(frozen=True)
class Constraints:
    """Every finite bound of the QP as one inequality ``n_i' z >= b_i``.

    ``row[i]`` is the row of ``C`` (-1 for a box bound), ``box[i]`` the variable of a box
    bound (-1 for a row), ``sign[i]`` +1 for a lower bound and -1 for an upper one,
    ``b0[i]`` a box bound's constant ``b_i``.
    """

    N: np.ndarray
    row: np.ndarray
    box: np.ndarray
    sign: np.ndarray
    b0: np.ndarray


def constraints(data: RungData) -> Constraints:
    """The inequalities of a rung's QP, box bounds first (see :class:`Constraints`)."""
    nz = data.nz
    eye = np.eye(nz)
    N, row, box, sign, b0 = [], [], [], [], []
    for i in range(nz):
        for s, bound in ((1.0, data.lb[i]), (-1.0, data.ub[i])):
            if np.isfinite(bound):
                N.append(s * eye[i])
                row.append(-1)
                box.append(i)
                sign.append(s)
                b0.append(s * bound)
    for j in range(data.C.shape[0]):
        for s, bound in ((1.0, data.l0[j]), (-1.0, data.u0[j])):
            if np.isfinite(bound):
                N.append(s * data.C[j])
                row.append(j)
                box.append(-1)
                sign.append(s)
                b0.append(0.0)
    return Constraints(np.array(N).reshape(-1, nz), np.array(row, dtype=int),
                       np.array(box, dtype=int), np.array(sign), np.array(b0))


#: The names of the QP's code and data that each rung of the ladder has its own of.
_RUNG_NAMES = ("JA", "RA", "bscale", "hyp", "qp_vectors", "slack", "jtn", "add_constraint",
               "delete_constraint", "settle", "warm_start", "verify", "polish", "finish", "dot4",
               "dual_step", "qp_solve",
               "NZ", "MI", "MC", "MH", "KG", "KGW", "KGH", "CL0", "CU0", "ROW_O", "ROW_CH",
               "MSOFT", "HQ", "J0", "CI_PTR", "CI_IDX", "CI_VAL", "CI_ROW", "CI_SIGN", "CI_B0",
               "G_SLACK", "R_ID")


def _rung(rd: RungData, r: int) -> tuple[list[str], str, int]:
    """One rung's ``(arrays and defines, QP code, inequalities)``; names suffixed for r > 0."""
    suffix = "" if r == 0 else f"_R{r}"
    cons = constraints(rd)
    lines = [f"#define {name}{suffix} {value}" for name, value in (
        ("MC", rd.C.shape[0]), ("MH", rd.m_hard), ("G_SLACK", repr(rd.g_slack)), ("R_ID", r))]
    if r:  # the first rung's NZ and MI are the header's
        lines += [f"#define NZ{suffix} {rd.nz}", f"#define MI{suffix} {cons.row.size}"]
    for name, values, ctype in (
            ("KG", rd.K_g, "real"), ("KGW", rd.K_gw, "real"), ("KGH", rd.K_gh, "real"),
            ("CL0", rd.l0, "real"), ("CU0", rd.u0, "real"), ("ROW_O", rd.row_O, "real"),
            ("ROW_CH", rd.row_channel, "int"), ("MSOFT", rd.M_soft, "real"),
            ("HQ", rd.H, "real"), ("J0", qp_factor(rd.H), "real"),
            ("CI_ROW", cons.row, "int"), ("CI_SIGN", cons.sign.astype(int), "int"),
            ("CI_B0", cons.b0, "real")):
        lines.append(_array(name + suffix, values, ctype))
    lines += _sparse(cons.N, "CI", suffix)
    code = QP
    if r:
        for name in _RUNG_NAMES:
            code = re.sub(rf"\b{name}\b", name + suffix, code)
    return lines, code, cons.row.size


def _num(x: float) -> str:
    if np.isnan(x):
        raise ConfigurationError("mpc: a constant of the controller is NaN")
    if np.isinf(x):
        return "INFINITY" if x > 0 else "-INFINITY"
    return repr(float(x))


def _array(name: str, values: np.ndarray, ctype: str = "real") -> str:
    flat = np.asarray(values).reshape(-1)
    if ctype == "int":
        items = [str(int(v)) for v in flat]
    else:
        items = [_num(float(v)) for v in flat]
    body = ", ".join(items) if items else "0"
    text = "\n    ".join(_wrap(body))
    return f"static const {ctype} {name}[{max(1, flat.size)}] = {{\n    {text}}};"


def _wrap(body: str, width: int = 96) -> list[str]:
    out, line = [], ""
    for item in body.split(", "):
        piece = item + ", "
        if len(line) + len(piece) > width and line:
            out.append(line.rstrip())
            line = ""
        line += piece
    out.append(line.rstrip().rstrip(","))
    return out


def _sparse(N: np.ndarray, name: str = "CI", suffix: str = "") -> list[str]:
    """``N`` as compressed rows: ``NAME_PTR``, ``NAME_IDX``, ``NAME_VAL`` (+ ``suffix``)."""
    ptr, idx, val = [0], [], []
    for row in N:
        nz = np.flatnonzero(row)
        idx.extend(nz.tolist())
        val.extend(row[nz].tolist())
        ptr.append(len(idx))
    return [_array(f"{name}_PTR{suffix}", np.array(ptr), "int"),
            _array(f"{name}_IDX{suffix}", np.array(idx), "int"),
            _array(f"{name}_VAL{suffix}", np.array(val))]


def check_prefix(prefix: str) -> str:
    """``prefix`` when it is a valid C identifier of at most 31 characters."""
    if not isinstance(prefix, str) or not _PREFIX.match(prefix):
        raise ConfigurationError(
            f"prefix: expected a C identifier (letters, digits, _; at most 31 characters), "
            f"found {prefix!r}")
    return prefix


def qp_factor(H: np.ndarray) -> np.ndarray:
    """``J0 = L^{-T}`` with ``H = L L'`` (the dual method's starting basis)."""
    L = np.linalg.cholesky(H)
    return scipy.linalg.solve_triangular(L, np.eye(H.shape[0]), lower=True).T


def default_max_iter(data: StepData) -> int:
    """The default iteration cap of the QP: three changes per constraint and variable."""
    return max(50, max(3 * (2 * rd.nz + 2 * rd.C.shape[0]) for rd in data.rungs))


def _data(data: StepData) -> list[str]:
    """The constant arrays of the step outside the QP."""
    arrays = [_array("UW_LO", data.u_window[0]), _array("UW_HI", data.u_window[1])]
    if data.T.size > 1:
        arrays.append(_array("TF", data.T[1:]))
    if data.nx:
        arrays += [_array("SS_F", data.ss_F), _array("SS_REST", data.ss_rest)]
    if data.gain is not None:
        Rinv = scipy.linalg.solve_triangular(data.R, np.eye(data.nv))
        arrays += [_array("GAIN", data.gain), _array("GAIN_W", Rinv @ data.K_pw),
                   _array("GAIN_H", Rinv @ data.K_ph)]
    else:
        arrays += [_array("K_C1", data.K_c1), _array("K_PW", data.K_pw),
                   _array("K_PH", data.K_ph), _array("RU", data.R)]
    if data.constrained:
        arrays += [
            _array("DU_MIN", data.du_min), _array("DU_MAX", data.du_max),
            _array("U_MIN", data.u_min), _array("U_MAX", data.u_max),
            *_sparse(np.hstack([data.W, data.E]).reshape(data.c.size, -1), "FWE"),
            _array("FC", data.c)]
    return arrays


def render(data: StepData, prefix: str = "ofmpc", real: str = "double",
           max_iter: int | None = None) -> tuple[str, str]:
    """The text of ``(PREFIX.h, PREFIX.c)`` for the step of ``data``."""
    prefix = check_prefix(prefix)
    if real not in REALS:
        raise ConfigurationError(f"real: expected 'double' or 'float', found {real!r}")
    ctype, fabs, sqrt, huge, feas, dep, floor = REALS[real]
    cap = default_max_iter(data) if max_iter is None else max_iter
    if isinstance(cap, bool) or not isinstance(cap, (int, np.integer)) or not 1 <= cap <= 10**6:
        raise ConfigurationError(f"max_iter: expected an integer in 1..1e6, found {max_iter!r}")
    rungs = [_rung(rd, r) for r, rd in enumerate(data.rungs)] if data.constrained else []
    mi = rungs[0][2] if rungs else 0
    mia = max([1, data.C.shape[0]] + [m for _, _, m in rungs])
    nza = max([1] + [rd.nz for rd in data.rungs])
    summary = (f"ny={data.ny} nu={data.nu} n={data.n} N={data.N} Nu={data.Nu} nz={data.nz} "
               f"inequalities={mi} rungs={len(rungs)} real={real}")
    sizes = {"NY": data.ny, "NU": data.nu, "HS": data.hs, "NV": data.nv, "NZ": data.nz,
             "MI": mi, "NZA": nza, "MIA": mia, "NWY": data.K_pw.shape[1]}
    defines = {
        "NMOD": data.n, "O_U": data.o, "NF": data.c.size if data.constrained else 0,
        "HAS_LIMITS": int(data.has_limits), "LADDER": int(len(rungs) > 1),
        "POSITIONAL": int(data.positional),
        "CONSTRAINED": int(data.constrained), "FAST_PATH": int(data.fast_path),
        "WARM_START": int(data.warm_start), "EXPLICIT_GAIN": int(data.gain is not None),
        "MAXIT": int(cap), "MAX_ABS": repr(huge), "DATA_RANGE": repr(min(data.data_range, huge)),
        "KKT_TOL": repr(max(data.kkt_tol, floor)), "FEAS_TOL": repr(feas), "DEP_TOL": repr(dep),
        "MT": data.T.size - 1, "RAW": data.raw, "PF": data.p, "QF": data.q, "SS_NX": data.nx,
        "TSUM": repr(float(data.T.sum())), "G_T": repr(1.0 / float(data.T.sum())),
        "NDV": data.nd, "VO": data.vo, "NP": data.N,
    }
    arrays = _data(data) + [line for lines, _, _ in rungs for line in lines]
    subst = {"@SUMMARY@": summary, "@REAL@": ctype, "@FABS@": fabs, "@SQRT@": sqrt,
             "@DEFINES@": "\n".join(f"#define {k} {v}" for k, v in defines.items()),
             "@DATA@": "\n".join(arrays), "@QP@": "".join(code for _, code, _ in rungs),
             "@DIST_MEASURE@": DIST_MEASURE, "@DIST_API@": DIST_API if data.nd else "",
             "@DIST_HEADER@": DIST_HEADER.replace("@NDV@", str(data.nd)) if data.nd else ""}
    header = HEADER
    for key, value in sizes.items():
        header = header.replace(f"@{key}@", str(value))
    source = STEP
    for key, value in subst.items():
        header = header.replace(key, value)
        source = source.replace(key, value)
    header = header.replace("@PU@", prefix.upper()).replace("@P@", prefix)
    source = source.replace("@PU@", prefix.upper()).replace("@P@", prefix)
    return header, source
