"""The paper's Section V, reproduced: ``ofmpc demo paper``.

Plant (33) ``1/(s^2 + 2 s + 1)`` simulated exactly between samples; model (34) from (33)
by zero-order hold at 0.1 s; ``N = Nu = 10``, ``No = 0``, ``Qy = 1``, ``Qu = 0.1`` (stiff)
or ``4`` (soft).

* Fig. 2 -- positional MPC, stiff: the offset of a positional law.
* Fig. 3 -- offset-free (incremental) MPC, stiff.
* Fig. 4/5 -- offset-free MPC, soft, with model mismatch (plant gain +20 %, slower
  poles), a constant input disturbance whose level changes at 50, 70, 100, 120, 160 and
  200 s, and a sinusoidal reference from 20 to 60 s.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import control
import numpy as np

from .controller import MPC
from .models import ARXModel
from .predictor import Form
from .signals import Signal, sinusoid, steps
from .simulation import simulate
from .trajectory import Trajectory

PLANT_33 = control.tf([1.0], [1.0, 2.0, 1.0])
#: The mismatched plant of Fig. 4-5: gain 1.2, poles at -0.8 and -1.1 (nominal: -1, -1).
PLANT_MISMATCH = control.tf([1.2 * 0.88], [1.0, 1.9, 0.88])
DISTURBANCE_TIMES = (50.0, 70.0, 100.0, 120.0, 160.0, 200.0)
DISTURBANCE_LEVELS = (0.2, -0.1, 0.3, 0.0, -0.25, 0.1)


@dataclass
class Case:
    """One simulated case of the paper's Section V.

    Attributes
    ----------
    name
        Short key, also the figure's file name (``"fig2"``, ``"fig3"``, ``"fig4"``).
    title
        The figure's title.
    trajectory
        The closed-loop record.
    phases
        ``(t0, t1)`` intervals over which the reference and the disturbance are constant; the
        steady-state error is read at the end of each.
    """

    name: str
    title: str
    trajectory: Trajectory
    phases: list[tuple[float, float]]  # constant phases (w and d constant)


def paper_model() -> ARXModel:
    """Model (34): the ZOH discretisation of (33) at 0.1 s."""
    return ARXModel.from_control(PLANT_33, dt=0.1)


def _step_reference() -> Signal:
    return steps([1.0, 10.0, 20.0], [1.0, 0.5, 1.5])


def _soft_reference() -> Signal:
    # 1 from 5 s; a sinusoid around 1 from 20 to 60 s; steps at 130 s and 180 s.
    base = steps([5.0, 130.0, 180.0], [1.0, 0.5, 1.2])
    return base + sinusoid(0.4, 20.0, start=20.0, stop=60.0)


def run_cases(solver: str = "qr") -> list[Case]:
    """Simulate the paper's Fig. 2, 3 and 4-5 with model (34) on plant (33).

    Parameters
    ----------
    solver
        The backend of every controller.

    Returns
    -------
    list of Case
        Positional (Fig. 2) and offset-free (Fig. 3) control of the nominal plant, then
        offset-free control of the mismatched plant under input disturbances (Fig. 4-5).
    """
    model = paper_model()
    cases = []
    cases_spec: tuple[tuple[str, Form, str], ...] = (
        ("fig2", "positional", "Fig. 2: positional MPC, stiff (offset)"),
        ("fig3", "incremental", "Fig. 3: offset-free MPC, stiff"),
    )
    for name, form, title in cases_spec:
        mpc = MPC(model, N=10, Nu=10, No=0, Qy=1.0, Qu=0.1, form=form, solver=solver)
        traj = simulate(mpc, PLANT_33, 300, reference=_step_reference())
        cases.append(Case(name, title, traj, [(1.0, 10.0), (10.0, 20.0), (20.0, 30.0)]))
    mpc = MPC(model, N=10, Nu=10, No=0, Qy=1.0, Qu=4.0, solver=solver)
    d = steps(DISTURBANCE_TIMES, DISTURBANCE_LEVELS)
    traj = simulate(mpc, PLANT_MISMATCH, 2500, reference=_soft_reference(), input_disturbance=d)
    switch = sorted({60.0, *DISTURBANCE_TIMES[1:], 130.0, 180.0, 250.0})
    cases.append(
        Case(
            "fig4",
            "Fig. 4-5: offset-free MPC, soft, mismatch and disturbance d(t)",
            traj,
            list(zip(switch[:-1], switch[1:], strict=True)),
        )
    )
    return cases


def table(cases: list[Case]) -> str:
    """Steady-state error ``w - y`` at the end of each constant phase (last sample)."""
    lines = [f"{'case':<6} {'phase [s]':<14} {'w':>7} {'y':>12} {'e = w - y':>12}"]
    for case in cases:
        tr = case.trajectory
        for t0, t1 in case.phases:
            k = int(np.nonzero(tr.window(t0, t1))[0][-1])
            lines.append(
                f"{case.name:<6} {f'{t0:g}-{t1:g}':<14} {tr.w[k, 0]:>7.3f} "
                f"{tr.y_true[k, 0]:>12.8f} {tr.e[k, 0]:>12.3e}"
            )
    return "\n".join(lines)


def write_figures(cases: list[Case], out: Path) -> list[Path]:
    """Write the PNG figures of ``cases`` into folder ``out`` (needs matplotlib).

    Returns
    -------
    list of Path
        The files written: one per case, and ``fig5.png`` (the error detail) for ``fig4``.
    """
    from .plotting import plot_trajectory

    paths = []
    for case in cases:
        if case.name == "fig4":
            paths.append(
                plot_trajectory(
                    case.trajectory, out / "fig4.png", case.title, panels=("wy", "u", "d")
                )
            )
            paths.append(
                plot_trajectory(
                    case.trajectory,
                    out / "fig5.png",
                    "Fig. 5: detail of e(t) = w(t) - y(t)",
                    panels=("e",),
                )
            )
        else:
            paths.append(
                plot_trajectory(
                    case.trajectory, out / f"{case.name}.png", case.title, panels=("wy", "u", "e")
                )
            )
    return paths


def main(out: str | Path = "out", plots: bool = True, solver: str = "qr") -> int:
    """``ofmpc demo paper``: print the steady-state error table and write the figures.

    Parameters
    ----------
    out
        Folder of the figures.
    plots
        ``False`` prints the table only.
    solver
        The backend of every controller.

    Returns
    -------
    int
        The exit status, 0 (figures are skipped with a note when matplotlib is missing).
    """
    cases = run_cases(solver)
    print("Paper Section V: steady-state error at the end of each constant phase")
    print(table(cases))
    if plots:
        try:
            paths = write_figures(cases, Path(out))
        except ImportError as exc:
            print(f"figures skipped: {exc}")
        else:
            print("figures: " + ", ".join(str(p) for p in paths))
    return 0
