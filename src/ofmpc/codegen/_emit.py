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
from ._c_qp import QP
from ._c_step import HEADER, STEP
from ._extract import StepData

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


def constraints(data: StepData) -> Constraints:
    """The inequalities of ``data``'s QP, box bounds first (see :class:`Constraints`)."""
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


def _sparse(N: np.ndarray, name: str = "CI") -> list[str]:
    """``N`` as compressed rows: ``NAME_PTR``, ``NAME_IDX``, ``NAME_VAL``."""
    ptr, idx, val = [0], [], []
    for row in N:
        nz = np.flatnonzero(row)
        idx.extend(nz.tolist())
        val.extend(row[nz].tolist())
        ptr.append(len(idx))
    return [_array(f"{name}_PTR", np.array(ptr), "int"),
            _array(f"{name}_IDX", np.array(idx), "int"), _array(f"{name}_VAL", np.array(val))]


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
    return max(50, 3 * (2 * data.nz + 2 * data.C.shape[0]))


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
    cons = constraints(data)
    mi = cons.row.size if data.constrained else 0
    mc = data.C.shape[0]
    summary = (f"ny={data.ny} nu={data.nu} n={data.n} N={data.N} Nu={data.Nu} nz={data.nz} "
               f"inequalities={mi} real={real}")
    sizes = {"NY": data.ny, "NU": data.nu, "HS": data.hs, "NV": data.nv, "NZ": data.nz,
             "MI": mi, "NZA": max(1, data.nz), "MIA": max(1, mi, mc),
             "NWY": data.K_pw.shape[1]}
    defines = {
        "NMOD": data.n, "O_U": data.o, "NF": data.c.size if data.constrained else 0,
        "MC": mc, "MH": data.m_hard, "HAS_LIMITS": int(data.has_limits),
        "CONSTRAINED": int(data.constrained), "FAST_PATH": int(data.fast_path),
        "WARM_START": int(data.warm_start), "EXPLICIT_GAIN": int(data.gain is not None),
        "MAXIT": int(cap), "MAX_ABS": repr(huge), "DATA_RANGE": repr(min(data.data_range, huge)),
        "KKT_TOL": repr(max(data.kkt_tol, floor)), "FEAS_TOL": repr(feas), "DEP_TOL": repr(dep),
        "G_SLACK": repr(data.g_slack), "MT": data.T.size - 1, "RAW": data.raw,
        "PF": data.p, "QF": data.q, "TSUM": repr(float(data.T.sum())),
        "G_T": repr(1.0 / float(data.T.sum())),
    }
    arrays = [_array("UW_LO", data.u_window[0]), _array("UW_HI", data.u_window[1])]
    if data.T.size > 1:
        arrays.append(_array("TF", data.T[1:]))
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
            _array("FC", data.c),
            _array("KG", data.K_g), _array("KGW", data.K_gw), _array("KGH", data.K_gh),
            _array("CL0", data.l0), _array("CU0", data.u0),
            _array("ROW_O", data.row_O), _array("ROW_CH", data.row_channel, "int"),
            _array("MSOFT", data.M_soft), _array("HQ", data.H),
            _array("J0", qp_factor(data.H)),
            *_sparse(cons.N), _array("CI_ROW", cons.row, "int"),
            _array("CI_SIGN", cons.sign.astype(int), "int"), _array("CI_B0", cons.b0),
        ]
    subst = {"@SUMMARY@": summary, "@REAL@": ctype, "@FABS@": fabs, "@SQRT@": sqrt,
             "@DEFINES@": "\n".join(f"#define {k} {v}" for k, v in defines.items()),
             "@DATA@": "\n".join(arrays), "@QP@": QP if data.constrained else ""}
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
