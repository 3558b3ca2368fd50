"""Figures of a simulation (the paper's figures 3-5 and more), as PNG files.

* figure 3 (``fig3_robot.png``): the robot drawn at several instants, the three
  tips pulled together from the inconsistent start, desired and actual TCP path;
* figure 4 (``fig4_coupling_errors.png``): ``(r3e - r1e)·ex`` and ``·ey`` over time;
* figure 5 (``fig5_joint_forces.png``): the joint force on arm 1 over time;
* ``torques.png`` and ``tracking_error.png``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np


def _plt():
    import matplotlib

    if matplotlib.get_backend().lower() not in ("agg", "module://matplotlib_inline.backend_inline"):
        try:
            matplotlib.use("Agg")
        except Exception:  # noqa: BLE001 - keep whatever backend works
            pass
    import matplotlib.pyplot as plt

    return plt


def draw_robot(ax: Any, params: Any, q: np.ndarray, *, color: str = "C0", alpha: float = 1.0,
               label: str | None = None) -> None:
    """Draw every arm (base, elbow, tip) at the joint angles ``q``."""
    from closedchain.model.kinematics import elbow_position, tip_position

    for i, arm in enumerate(params.arms):
        base = np.array(arm.base)
        elbow = elbow_position(arm, q[2 * i])
        tip = tip_position(arm, q[2 * i], q[2 * i + 1])
        pts = np.array([base, elbow, tip])
        ax.plot(pts[:, 0], pts[:, 1], "-o", color=color, alpha=alpha, ms=3, lw=1.5,
                label=label if i == 0 else None)
        ax.plot(*base, "ks", ms=6)


def fig_robot(result: Any, instants: int = 5):
    """Figure 3: the robot at several instants (left) and, zoomed, the tips (right)."""
    plt = _plt()
    fig, (ax, zoom) = plt.subplots(1, 2, figsize=(11, 5.5))
    t = result.t
    times = [0.0, 0.05, 0.1, 0.3][: max(1, instants - 1)] + [float(t[-1])]
    cmap = plt.get_cmap("viridis")
    for k, tk in enumerate(times):
        i = int(np.argmin(np.abs(t - tk)))
        for a in (ax, zoom):
            draw_robot(a, result.params, result.q[i], color=cmap(k / max(len(times) - 1, 1)),
                       alpha=0.85, label=f"t = {t[i]:.2f} s")
    for a in range(result.n_arms):
        zoom.plot(result.tips[:, a, 0], result.tips[:, a, 1], lw=1.0, alpha=0.8,
                  label=f"tip of arm {a + 1}")
        zoom.plot(*result.tips[0, a], "x", color="k", ms=6)
    for a in (ax, zoom):
        if result.reference is not None:
            a.plot(result.reference[:, 0], result.reference[:, 1], "k--", lw=1.2,
                   label="desired TCP path")
        a.plot(result.tcp[:, 0], result.tcp[:, 1], "r-", lw=1.0, label="actual TCP")
        a.set_aspect("equal")
        a.set_xlabel("x in m")
        a.set_ylabel("y in m")
        a.grid(alpha=0.3)
    pts = np.vstack([result.tips.reshape(-1, 2)]
                    + ([result.reference] if result.reference is not None else []))
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    pad = 0.1 * max(hi - lo) + 1e-3
    zoom.set_xlim(lo[0] - pad, hi[0] + pad)
    zoom.set_ylim(lo[1] - pad, hi[1] + pad)
    ax.set_title("Figure 3: the robot at several instants")
    zoom.set_title("zoom: tips pulled together (x: start), TCP path")
    zoom.legend(fontsize=7, loc="best")
    return fig


def fig_coupling(result: Any):
    plt = _plt()
    fig, ax = plt.subplots(figsize=(7, 4))
    d = result.tips[:, -1, :] - result.tips[:, 0, :]  # r_ne - r_1e
    n = result.n_arms
    ax.plot(result.t, d[:, 0], label=f"(r{n}e - r1e)·ex")
    ax.plot(result.t, d[:, 1], label=f"(r{n}e - r1e)·ey")
    ax.set_xlabel("t in s")
    ax.set_ylabel("coupling error in m")
    ax.set_title(f"Figure 4: coupling error between arm 1 and arm {n}")
    ax.set_xlim(0, min(float(result.t[-1]), 0.5) if result.t[-1] > 0 else 1)
    ax.legend()
    ax.grid(alpha=0.3)
    return fig


def fig_forces(result: Any):
    plt = _plt()
    fig, ax = plt.subplots(figsize=(7, 4))
    ax.plot(result.t, result.F[:, 0], label="F1x")
    ax.plot(result.t, result.F[:, 1], label="F1y")
    ax.set_xlabel("t in s")
    ax.set_ylabel("joint force in N")
    ax.set_title("Figure 5: joint forces acting on arm 1")
    ax.legend()
    ax.grid(alpha=0.3)
    return fig


def fig_torques(result: Any):
    plt = _plt()
    fig, ax = plt.subplots(figsize=(7, 4))
    for i in range(result.n_arms):
        ax.plot(result.t, result.tau[:, i], label=f"tau{i + 1}")
    ax.plot(result.t, result.tau.sum(axis=1), "k--", lw=1, label="sum tau (y3)")
    ax.set_xlabel("t in s")
    ax.set_ylabel("drive torque in N m")
    ax.set_title("Drive torques")
    ax.legend()
    ax.grid(alpha=0.3)
    return fig


def fig_tracking(result: Any):
    plt = _plt()
    fig, ax = plt.subplots(figsize=(7, 4))
    err = result.tracking_error
    ax.semilogy(result.t, np.maximum(np.abs(err[:, 0]), 1e-16), label="|e_x|")
    ax.semilogy(result.t, np.maximum(np.abs(err[:, 1]), 1e-16), label="|e_y|")
    ax.set_xlabel("t in s")
    ax.set_ylabel("TCP tracking error in m")
    ax.set_title("TCP tracking error (poles at -5)")
    ax.legend()
    ax.grid(alpha=0.3, which="both")
    return fig


def plot_all(result: Any, out_dir: str | Path | None = None, *, dpi: int = 120) -> dict[str, Any]:
    """All figures; written as PNG into ``out_dir`` when given (atomically)."""
    from closedchain.cache import write_atomic

    plt = _plt()
    figs = {"fig3_robot": fig_robot(result), "fig4_coupling_errors": fig_coupling(result),
            "fig5_joint_forces": fig_forces(result), "torques": fig_torques(result)}
    if result.reference is not None:
        figs["tracking_error"] = fig_tracking(result)
    paths = {}
    if out_dir is not None:
        import io

        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        for name, fig in figs.items():
            fig.tight_layout()
            buf = io.BytesIO()
            fig.savefig(buf, format="png", dpi=dpi)
            write_atomic(out / f"{name}.png", buf.getvalue())
            paths[name] = out / f"{name}.png"
            plt.close(fig)
        return paths
    return figs
