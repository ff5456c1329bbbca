"""Generate the small QP set of ``ofmpc bench qp`` (qpsolvers' ``Problem`` npz layout).

    python benchmarks/qp_set/make_qp_set.py [OUT_DIR]     (default: this folder)

Condensed MPC QPs over the input sequence ``U = [u_0; ...; u_{N-1}]`` of a discrete
state-space model ``x+ = A x + B u, y = Cy x``:

.. math::

    \\min_U \\|Q_y (\\Phi x_0 + \\Gamma U - R)\\|^2 + \\|Q_u (D U - E u_{-1})\\|^2

(in qpsolvers' form ``1/2 U^T P U + q^T U``: ``P = 2 (\\Gamma^T Q_y^2 \\Gamma + D^T Q_u^2 D)``),
with amplitude limits as the box ``lb <= U <= ub``, rate limits as rows ``G`` of ``D U``,
and optionally hard output limits (rows of ``\\Gamma``) and a terminal equality ``y_N = r``
(rows ``A, b``).  Families (the file name says which):

* ``servo_N*``, ``mimo_*``: limits active at the optimum (a reference step from rest,
  a disturbance-shifted state);
* ``psd_*``: an over-actuated plant (2 inputs, 1 output) with ``Qu = 0``: ``P`` is
  singular, bounded by the box;
* ``terminal_*``: a terminal equality row;
* ``infeasible_*``: a terminal equality out of reach of the rate limits (infeasible; the
  interior-point and ADMM solvers give a certificate);
* ``scaled_*``: the servo with inputs in micro-units and outputs in kilo-units (entries
  of ``P`` and ``G`` spread over 12 decades).

Deterministic (fixed seeds); rerun it to regenerate the files exactly.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
from qpsolvers import Problem


def servo(dt: float = 0.05) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``10 / (s (0.1 s + 1))`` discretised (ZOH): an integrating servo."""
    a = np.exp(-dt / 0.1)
    A = np.array([[1.0, 0.1 * (1 - a)], [0.0, a]])
    B = np.array([[10 * (dt - 0.1 * (1 - a))], [10 * (1 - a)]])
    return A, B, np.array([[1.0, 0.0]])


def random_plant(rng: np.random.Generator, nx: int, nu: int, ny: int):
    A = rng.standard_normal((nx, nx))
    A *= 0.9 / max(abs(np.linalg.eigvals(A)))
    return A, rng.standard_normal((nx, nu)), rng.standard_normal((ny, nx))


def condensed(A, B, Cy, N: int, x0, u_prev, r, Qy=1.0, Qu=0.1, du=None, u=None, y=None,
              terminal: bool = False) -> Problem:
    nx, nu = B.shape
    ny = Cy.shape[0]
    Phi = np.vstack([Cy @ np.linalg.matrix_power(A, k + 1) for k in range(N)])
    Gam = np.zeros((N * ny, N * nu))
    for k in range(N):
        for j in range(k + 1):
            Gam[k * ny:(k + 1) * ny, j * nu:(j + 1) * nu] = (
                Cy @ np.linalg.matrix_power(A, k - j) @ B)
    D = np.eye(N * nu) - np.eye(N * nu, k=-nu)
    E = np.zeros((N * nu, nu))
    E[:nu] = np.eye(nu)
    R = np.tile(np.atleast_1d(r), N)
    W, V = Qy**2 * np.eye(N * ny), Qu**2 * np.eye(N * nu)
    free = Phi @ x0 - R
    P = 2 * (Gam.T @ W @ Gam + D.T @ V @ D)
    q = 2 * (Gam.T @ W @ free - D.T @ V @ E @ u_prev)
    G_rows, h_rows = [], []
    if du is not None:
        G_rows += [D, -D]
        h_rows += [du + E @ u_prev, du - E @ u_prev]
    if y is not None:
        G_rows += [Gam, -Gam]
        h_rows += [y - Phi @ x0, y + Phi @ x0]
    G = np.vstack(G_rows) if G_rows else None
    h = np.concatenate(h_rows) if h_rows else None
    Aeq = beq = None
    if terminal:
        Aeq = Gam[-ny:]
        beq = np.atleast_1d(r) - (Phi @ x0)[-ny:]
    lb = ub = None
    if u is not None:
        lb, ub = np.full(N * nu, -u), np.full(N * nu, u)
    return Problem(P=0.5 * (P + P.T), q=q, G=G, h=h, A=Aeq, b=beq, lb=lb, ub=ub)


def problems() -> dict[str, Problem]:
    out: dict[str, Problem] = {}
    A, B, Cy = servo()
    rng = np.random.default_rng(16)
    for N in (10, 20, 40):
        for k in range(4):
            x0 = np.array([rng.uniform(-0.5, 0.5), rng.uniform(-2, 2)])
            out[f"servo_N{N}_{k}"] = condensed(
                A, B, Cy, N, x0, np.array([rng.uniform(-3, 3)]), r=1.0, Qu=0.05,
                du=np.full(N, 2.0), u=12.0, y=np.full(N, 1.02) if k % 2 else None)
    Am, Bm, Cm = random_plant(np.random.default_rng(3), 4, 2, 2)
    for k in range(4):
        x0 = rng.standard_normal(4)
        out[f"mimo_N15_{k}"] = condensed(Am, Bm, Cm, 15, x0, np.zeros(2), r=[2.0, -1.0],
                                         du=np.full(30, 0.3), u=1.0)
    Ap, Bp, Cp = random_plant(np.random.default_rng(5), 3, 2, 1)
    for k in range(2):
        out[f"psd_N12_{k}"] = condensed(Ap, Bp, Cp, 12, rng.standard_normal(3), np.zeros(2),
                                        r=3.0, Qu=0.0, u=0.5 + k)
    for k in range(2):
        x0 = np.array([0.0, rng.uniform(-1, 1)])
        out[f"terminal_N20_{k}"] = condensed(A, B, Cy, 20, x0, np.zeros(1), r=1.0,
                                             du=np.full(20, 2.0), u=12.0, terminal=True)
    out["infeasible_N10_0"] = condensed(A, B, Cy, 10, np.zeros(2), np.zeros(1), r=5.0,
                                        du=np.full(10, 0.05), u=12.0, terminal=True)
    for k in range(2):
        base = out[f"servo_N20_{k}"]
        su, sy = 1e-6, 1e3  # U in micro-units; cost and rows rescaled accordingly
        out[f"scaled_N20_{k}"] = Problem(
            P=base.P * su**2 * sy, q=base.q * su * sy,
            G=base.G * su * 1e-4, h=base.h * 1e-4,
            lb=base.lb / su, ub=base.ub / su)
    return out


def main(argv: list[str]) -> int:
    folder = Path(argv[1]) if len(argv) > 1 else Path(__file__).parent
    folder.mkdir(parents=True, exist_ok=True)
    for name, problem in problems().items():
        problem.save(str(folder / f"{name}.npz"))
    print(f"{len(problems())} problems written to {folder}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv))
