"""Figures of a simulation (the paper's figures 3-5 and more), as PNG files.

* figure 3 (``fig3_robot.png``): the robot drawn at several instants, the three
  tips pulled together from the inconsistent start, desired and actual TCP path;
* figure 4 (``fig4_coupling_errors.png``): ``(r3e - r1e)·ex`` and ``·ey`` over time;
* figure 5 (``fig5_joint_forces.png``): the joint force on arm 1 over time;
* ``torques.png`` and ``tracking_error.png``.

Any mechanism's run (:func:`plot_mechanism`): ``states.png`` (coordinates and
speeds), ``constraints.png`` (|residuals| on a log scale and the constraint
forces), ``tracking.png`` (outputs against references) and ``sketch.png``
(the stick figure of the declared points at several instants).
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

    from closedchain.params import RobotParameters
    from closedchain.simulation.results import SimulationResult
    from closedchain.simulation.trajectory import Trajectory


class _Figures:
    """The three pyplot calls the figures use, on plain :class:`~matplotlib.figure.Figure`
    objects with an Agg canvas: no pyplot, no backend switch, no global figure list (the
    caller's matplotlib state stays as it was)."""

    @staticmethod
    def subplots(*args: Any, figsize: Any = None, **kw: Any) -> tuple[Any, Any]:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure

        fig = Figure(figsize=figsize)
        FigureCanvasAgg(fig)
        return fig, fig.subplots(*args, **kw)

    @staticmethod
    def get_cmap(name: str) -> Any:
        import matplotlib

        return matplotlib.colormaps[name]

    @staticmethod
    def close(fig: Any) -> None:  # nothing to release: no pyplot registry
        return None


def _plt() -> type[_Figures]:
    return _Figures


def draw_robot(ax: Axes, params: RobotParameters, q: np.ndarray, *, color: str = "C0",
               alpha: float = 1.0, label: str | None = None) -> None:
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


def fig_robot(result: SimulationResult, instants: int = 5) -> Figure:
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


def fig_coupling(result: SimulationResult) -> Figure:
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


def fig_forces(result: SimulationResult) -> Figure:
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


def fig_torques(result: SimulationResult) -> Figure:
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


def fig_tracking(result: SimulationResult) -> Figure:
    plt = _plt()
    fig, ax = plt.subplots(figsize=(7, 4))
    err = result.tracking_error
    if err is None:
        raise ValueError("fig_tracking: the run tracks no reference")
    ax.semilogy(result.t, np.maximum(np.abs(err[:, 0]), 1e-16), label="|e_x|")
    ax.semilogy(result.t, np.maximum(np.abs(err[:, 1]), 1e-16), label="|e_y|")
    ax.set_xlabel("t in s")
    ax.set_ylabel("TCP tracking error in m")
    ax.set_title("TCP tracking error (poles at -5)")
    ax.legend()
    ax.grid(alpha=0.3, which="both")
    return fig


def fig_prestress(policy: SimulationResult, fixed: SimulationResult) -> Figure:
    """The drive torques under the backlash-free policy against a fixed prestress run,
    with the policy's margin band (the same motion: the prestress is internal)."""
    plt = _plt()
    fig, (a, b) = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    for ax, res, title in ((a, fixed, "fixed prestress"), (b, policy, "backlash-free policy")):
        for i in range(res.tau.shape[1]):
            ax.plot(res.t, res.tau[:, i], lw=1.2, label=f"tau{i + 1}")
        ax.axhline(0.0, color="k", lw=0.6)
        ax.set_ylabel("N m")
        ax.set_title(title, fontsize=9)
        ax.grid(alpha=0.3)
    rep = policy.meta.get("prestress_policy") or {}
    if rep:
        for sign in set(rep.get("signs", [])):
            b.axhline(sign * rep["margin"], color="r", lw=0.8, ls="--")
    a.legend(fontsize=7, ncol=3)
    b.set_xlabel("t in s")
    return fig


def plot_all(result: SimulationResult, out_dir: str | Path | None = None, *,
             dpi: int = 120) -> dict[str, Any]:
    """All figures; written as PNG into ``out_dir`` when given (atomically)."""
    figs = {"fig3_robot": fig_robot(result), "fig4_coupling_errors": fig_coupling(result),
            "fig5_joint_forces": fig_forces(result), "torques": fig_torques(result)}
    if result.reference is not None:
        figs["tracking_error"] = fig_tracking(result)
    return _write(figs, out_dir, dpi)


# ------------------------------------------------------------------ any mechanism
#: samples drawn per line at most (a figure of 1e6 points per line shows nothing more)
MAX_POINTS = 1500


def _lines(ax: Any, t: np.ndarray, data: np.ndarray, names: Any, ylabel: str,
           log: bool = False) -> None:
    step = max(1, t.size // MAX_POINTS)
    t, data = t[::step], data[::step]
    for k, name in enumerate(names):
        y = np.abs(data[:, k]) if log else data[:, k]
        if log:
            ax.semilogy(t, np.maximum(y, 1e-17), lw=1.0, label=name)
        else:
            ax.plot(t, y, lw=1.0, label=name)
    ax.set_xlabel("t (s)")
    ax.set_ylabel(ylabel)
    ax.grid(alpha=0.3, which="both")
    if 0 < len(names) <= 12:
        ax.legend(fontsize=7, ncol=2)


def fig_states(traj: Trajectory) -> Figure:
    plt = _plt()
    m = traj.mechanism
    fig, (a, b) = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    _lines(a, traj.t, traj.q, m.coordinates, "coordinates")
    _lines(b, traj.t, traj.u, m.speeds, "speeds")
    a.set_title(m.name)
    return fig


def fig_constraints(traj: Trajectory) -> Figure:
    plt = _plt()
    m = traj.mechanism
    fig, (a, b) = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    _lines(a, traj.t, traj.residuals, m.constraints, "|residual| c", log=True)
    _lines(b, traj.t, traj.constraint_forces, [f"lambda_{c}" for c in m.constraints],
           "constraint forces")
    if not traj.settings.get("constraint_forces_unique", True):
        b.set_title("minimum-norm forces (redundant closure: not unique)", fontsize=9)
    return fig


def fig_outputs(traj: Trajectory) -> Figure:
    plt = _plt()
    fig, (a, b) = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    outputs, refs, err = traj.outputs, traj.references, traj.tracking_error
    if outputs is None or refs is None or err is None:
        raise ValueError("fig_outputs: the run tracks no outputs")
    for k, name in enumerate(traj.output_names):
        line, = a.plot(traj.t, outputs[:, k], lw=1.2, label=name)
        a.plot(traj.t, refs[:, k], "--", lw=1.0, color=line.get_color())
    a.set_ylabel("outputs (solid), references (dashed)")
    a.grid(alpha=0.3)
    a.legend(fontsize=7)
    _lines(b, traj.t, err, traj.output_names, "|tracking error|", log=True)
    return fig


def fig_sketch(traj: Trajectory, instants: int = 6) -> Figure:
    """The stick figure of the declared points, projected on the plane of largest extent."""
    plt = _plt()
    m = traj.mechanism
    pts = traj.declared["points"].reshape(traj.t.size, -1, 3)
    spread = pts.reshape(-1, 3).std(axis=0)
    ax_i, ax_j = sorted(np.argsort(spread)[-2:])
    fig, ax = plt.subplots(figsize=(6, 6))
    cmap = plt.get_cmap("viridis")
    ks = np.linspace(0, traj.t.size - 1, instants).astype(int)
    for n, k in enumerate(ks):
        c = cmap(n / max(len(ks) - 1, 1))
        for a, b in m.drawing.get("segments", ()):
            ax.plot(pts[k, [a, b], ax_i], pts[k, [a, b], ax_j], "-", color=c, lw=1.5)
        ax.plot(pts[k, :, ax_i], pts[k, :, ax_j], "o", color=c, ms=3,
                label=f"t = {traj.t[k]:.2f} s")
    axes = "xyz"
    ax.set_xlabel(f"{axes[ax_i]} (m)")
    ax.set_ylabel(f"{axes[ax_j]} (m)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    ax.set_title(f"{m.name}: stick figure (joint points and mass centres)")
    return fig


def plot_mechanism(traj: Trajectory, out_dir: str | Path | None = None, *, dpi: int = 110
                   ) -> dict[str, Any]:
    """The figures of any mechanism's run; PNG files in ``out_dir`` when given."""
    figs = {"states": fig_states(traj), "constraints": fig_constraints(traj)}
    if traj.outputs is not None:
        figs["tracking"] = fig_outputs(traj)
    points = traj.declared.get("points")
    if points is not None and points.shape[1] >= 3 and traj.t.size:
        figs["sketch"] = fig_sketch(traj)
    return _write(figs, out_dir, dpi)


def _write(figs: dict[str, Any], out_dir: str | Path | None, dpi: int) -> dict[str, Any]:
    from closedchain.cache import write_atomic

    plt = _plt()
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
