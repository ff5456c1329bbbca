"""
Adaptive offset-free MPC on a drifting plant
============================================

The paper's Sec. VI suggests an adaptive realisation with on-line identification.

The plant is the paper's ``1 / (s^2 + 2 s + 1)`` (eq. (33)) written as ``K / (tau s + 1)^2``;
between 40 s and 80 s its gain ``K`` drifts from 1 to 0.5 and its time constant ``tau``
from 1 s to 1.5 s.  Two controllers with the paper's stiff setting (N = Nu = 10,
Qy = 1, Qu = 0.1) track a +-1 square wave:

* fixed: :class:`ofmpc.MPC` on the paper's model, eq. (34);
* adaptive: :class:`ofmpc.AdaptiveMPC` starting from the same model, identifying an
  order-2 ARX model online (RLS on differenced data, forgetting 0.99) and rebuilding its
  predictor when the horizon step response changed by more than 5 %.

Both stay offset-free (incremental form); after the drift the fixed controller, whose
model has twice the real gain and too fast poles, rings at every set-point change; the
adaptive one does not.  The estimates move in steps at the set-point changes: that is
when the closed loop is excited (at rest the data carry no information and the
estimator's wind-up guard holds its covariance).  Run::

    python examples/adaptive_tracking.py --out out/adaptive

writes ``out/adaptive/adaptive_tracking.png``.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

import ofmpc

DT = 0.1
PAPER_MODEL = ofmpc.ARXModel(a=[-1.81, 0.82], b=[0.0047, 0.0044], dt=DT)  # eq. (34)
DRIFT = (40.0, 80.0)  # s: K 1 -> 0.5, tau 1 -> 1.5


def plant_parameters(t: float) -> tuple[float, float]:
    """Gain ``K`` and time constant ``tau`` at time ``t`` (linear drift over DRIFT)."""
    f = min(max((t - DRIFT[0]) / (DRIFT[1] - DRIFT[0]), 0.0), 1.0)
    return 1.0 - 0.5 * f, 1.0 + 0.5 * f


def true_arx(K: float, tau: float) -> np.ndarray:
    """``[a1, a2, b1, b2]`` of ``K / (tau s + 1)^2`` sampled with a zero-order hold."""
    p, r = np.exp(-DT / tau), DT / tau
    return np.array([-2 * p, p * p, K * (1 - p - r * p), K * (p * p - p + r * p)])


class DriftingPlant:
    """``K(t) / (tau(t) s + 1)^2`` as two cascaded lags (ofmpc's Plant protocol).

    Each :meth:`advance` holds ``u`` over one period with the parameters of that period
    (exact zero-order hold of the frozen system, in closed form).
    """

    ny = nu = 1
    dt = DT

    def reset(self, u0: np.ndarray | None = None) -> None:
        self.t = 0.0
        K, _ = plant_parameters(0.0)
        u = 0.0 if u0 is None else float(np.ravel(u0)[0])
        self.x = np.array([K * u, K * u])  # at rest

    def output(self) -> np.ndarray:
        return self.x[1:].copy()

    def advance(self, u: np.ndarray) -> None:
        K, tau = plant_parameters(self.t)
        p, r = np.exp(-DT / tau), DT / tau  # exact ZOH of x1' = (K u - x1)/tau, x2' = (x1 - x2)/tau
        Phi = np.array([[p, 0.0], [r * p, p]])
        Gamma = K * np.array([1.0 - p, 1.0 - p - r * p])
        self.x = Phi @ self.x + Gamma * float(np.ravel(u)[0])
        self.t += DT


def reference(t: float) -> float:
    return 1.0 if (t // 10.0) % 2 == 0 else -1.0  # +-1, switching every 10 s


def run(steps: int = 2000, noise: float = 1e-4, seed: int = 0) -> dict:
    """Both controllers against the drifting plant; returns the records."""
    controllers = {
        "fixed": ofmpc.MPC(PAPER_MODEL, N=10, Nu=10, Qy=1.0, Qu=0.1),
        "adaptive": ofmpc.AdaptiveMPC(PAPER_MODEL, N=10, Nu=10, Qy=1.0, Qu=0.1,
                                      forgetting=0.99, p0=10.0, update_every=10,
                                      change_tol=0.05),
    }
    t = np.arange(steps) * DT
    out: dict = {"t": t, "w": np.array([reference(tk) for tk in t]),
                 "truth": np.array([true_arx(*plant_parameters(tk)) for tk in t])}
    for name, mpc in controllers.items():
        plant, rng = DriftingPlant(), np.random.default_rng(seed)
        plant.reset()
        y, theta, rebuilt = np.zeros(steps), np.zeros((steps, 4)), np.zeros(steps, bool)
        for k in range(steps):
            y[k] = plant.output()[0]
            plant.advance(mpc.step(y[k] + noise * rng.standard_normal(), out["w"][k]))
            if isinstance(mpc, ofmpc.AdaptiveMPC):
                theta[k], rebuilt[k] = mpc.rls.theta[:, 0], mpc.last.rebuilt
        out[name] = {"y": y, "e": out["w"] - y, "theta": theta, "rebuilt": rebuilt,
                     "controller": mpc}
    after = t >= DRIFT[1]
    for name in controllers:
        out[name]["iae_after"] = float(np.abs(out[name]["e"][after]).sum() * DT)
    return out


def plot(res: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t, fx, ad = res["t"], res["fixed"], res["adaptive"]
    fig, ax = plt.subplots(4, 1, figsize=(9, 10), sharex=True)
    ax[0].plot(t, res["w"], "k:", label="w")
    ax[0].plot(t, fx["y"], label="y fixed model")
    ax[0].plot(t, ad["y"], label="y adaptive")
    ax[1].plot(t, fx["e"], label=f"fixed (IAE after drift {fx['iae_after']:.2f})")
    ax[1].plot(t, ad["e"], label=f"adaptive (IAE after drift {ad['iae_after']:.2f})")
    for i, name in enumerate(("a1", "a2")):
        ax[2].plot(t, ad["theta"][:, i], label=f"{name} estimated")
        ax[2].plot(t, res["truth"][:, i], "k--", lw=0.8)
    for i, name in enumerate(("b1", "b2")):
        ax[3].plot(t, ad["theta"][:, 2 + i], label=f"{name} estimated")
        ax[3].plot(t, res["truth"][:, 2 + i], "k--", lw=0.8)
    for tk in t[ad["rebuilt"]]:
        ax[3].axvline(tk, color="0.8", lw=0.6, zorder=0)
    ax[3].set_ylim(-0.002, 0.008)
    titles = ("output", "tracking error w - y", "denominator (dashed: true)",
              "numerator (dashed: true; grey: model rebuilt)")
    for a, title in zip(ax, titles, strict=True):
        a.axvspan(*DRIFT, color="orange", alpha=0.1)
        a.set_title(title, fontsize=9)
        a.legend(fontsize=8, loc="upper right")
    ax[-1].set_xlabel(f"t [{PAPER_MODEL.time_unit}]")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)


def main() -> None:
    parser = argparse.ArgumentParser(description="Adaptive offset-free MPC, drifting plant")
    parser.add_argument("--out", type=Path, default=Path("out/adaptive"), help="output directory")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--noise", type=float, default=1e-4, help="measurement noise std")
    args = parser.parse_args()
    res = run(noise=args.noise, seed=args.seed)
    fx, ad = res["fixed"], res["adaptive"]
    amp = ad["controller"]
    print(f"IAE after the drift (t >= {DRIFT[1]:g} s): fixed {fx['iae_after']:.3f}, "
          f"adaptive {ad['iae_after']:.3f} (ratio {ad['iae_after'] / fx['iae_after']:.3f})")
    print(f"adaptive: {amp.rebuilds} model rebuilds in {amp.checks} checks, "
          f"{amp.rejected} estimates rejected; final estimate {np.round(ad['theta'][-1], 5)}, "
          f"true {np.round(res['truth'][-1], 5)}")
    plot(res, args.out / "adaptive_tracking.png")
    print(f"figure: {args.out / 'adaptive_tracking.png'}")


if __name__ == "__main__":
    main()
