"""A workspace atlas of the robot: where the TCP can go, and how well (issue 10, part 2).

Over a grid covering the region every arm can reach, at rest (``dq = 0``) in the
elbow configuration of each arm:

* ``reachable``: every arm reaches the point strictly inside its annulus
  ``|l1 - l2| < |p - base| < l1 + l2`` (on the boundary an arm is stretched or folded);
* ``cond_coupling``: the condition number of ``J M^-1 J^T``, the matrix the coupling
  feedback inverts (paper eq. 25; it is singular at a constraint singularity);
* ``cond_decoupling``: the condition number of the decoupling matrix of the default
  tracking outputs (the TCP, and ``y3 = sum tau`` for three arms; paper §3.5); NaN
  where the robot has no default outputs (more than three arms);
* ``torque_per_force``: the largest drive torque needed per newton of static TCP force,
  over all force directions: with ``B tau + J_c^T F + J_e^T f = 0`` (the drives, the
  joint forces, the force ``f`` at the TCP), the joint forces are eliminated with the
  left null space ``N`` of ``J_c^T``; the smallest-norm torques are
  ``tau = -(N^T B)^+ N^T J_e^T f``, and the figure is the largest row norm of that map.

Everything is vectorised over the grid (numpy, and the compiled CasADi matrices mapped
over all points at once).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from closedchain.errors import ParameterError
from closedchain.params import RobotParameters, default_parameters

#: grid points per axis by default (45 x 45 = 2025 points)
DEFAULT_RESOLUTION = 45
#: a point counts as reachable when every arm is this far (m) inside its annulus
REACH_MARGIN = 1e-9
COLUMNS = ("x", "y", "reachable", "cond_coupling", "cond_decoupling", "torque_per_force")


@dataclass
class Atlas:
    """The workspace atlas: one entry per grid point (NaN where unreachable)."""

    params: RobotParameters
    x: np.ndarray
    y: np.ndarray
    reachable: np.ndarray
    cond_coupling: np.ndarray
    cond_decoupling: np.ndarray
    torque_per_force: np.ndarray
    resolution: int
    time_s: float
    notes: list[str] = field(default_factory=list)

    def columns(self) -> tuple[list[str], np.ndarray]:
        data = np.column_stack([self.x, self.y, self.reachable.astype(float),
                                self.cond_coupling, self.cond_decoupling,
                                self.torque_per_force])
        return list(COLUMNS), data

    def save(self, out_dir: str | Path) -> dict[str, Path]:
        """``workspace.csv`` and the heat maps (PNG) in ``out_dir``, each written atomically."""
        import io

        from closedchain.cache import write_atomic

        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        names, data = self.columns()
        text = ",".join(names) + "\n" + "\n".join(",".join(map(repr, row))
                                                  for row in data.tolist()) + "\n"
        paths = {"workspace": out / "workspace.csv"}
        write_atomic(paths["workspace"], text)
        for key, fig in self.figures().items():
            buf = io.BytesIO()
            fig.savefig(buf, format="png", dpi=110)
            paths[key] = out / f"{key}.png"
            write_atomic(paths[key], buf.getvalue())
        return paths

    def figures(self) -> dict[str, Any]:
        """Heat maps of the three measures, with the bases and the S3 path drawn in."""
        from closedchain.plotting import _plt

        plt = _plt()
        m = self.resolution
        xs, ys = self.x.reshape(m, m), self.y.reshape(m, m)
        path = _s3_path(self.params)
        figs = {}
        for key, values, label, log in (
                ("workspace_cond_coupling", self.cond_coupling, "log10 cond(J M^-1 J^T)", True),
                ("workspace_cond_decoupling", self.cond_decoupling,
                 "log10 cond(decoupling matrix)", True),
                ("workspace_torque_per_force", self.torque_per_force,
                 "largest drive torque per N of TCP force (N m / N)", False)):
            fig, ax = plt.subplots(figsize=(6.5, 5.5))
            z = values.reshape(m, m)
            if log:
                with np.errstate(divide="ignore", invalid="ignore"):
                    z = np.log10(z)
            if np.all(np.isnan(z)):
                ax.text(0.5, 0.5, "not available for this robot", ha="center",
                        transform=ax.transAxes)
            else:
                mesh = ax.pcolormesh(xs, ys, z, shading="nearest", cmap="viridis")
                fig.colorbar(mesh, ax=ax, label=label)
            for arm in self.params.arms:
                ax.plot(*arm.base, "ks", ms=6)
            if path is not None:
                ax.plot(path[:, 0], path[:, 1], "r-", lw=1.5, label="S3 path")
                ax.legend(loc="upper right", fontsize=8)
            ax.set_aspect("equal")
            ax.set_xlabel("x in m")
            ax.set_ylabel("y in m")
            ax.set_title(label)
            figs[key] = fig
        return figs


def _s3_path(params: RobotParameters) -> np.ndarray | None:
    from closedchain.simulation.scenario import get_scenario
    from closedchain.simulation.simulate import _prepare_run

    try:
        prep = _prepare_run(params, get_scenario("paper"), 1e-3, True)
    except Exception:  # noqa: BLE001 - a robot that cannot run S3: no path to draw
        return None
    if prep.reference is None:
        return None
    return prep.reference.path.sample(200)


def arm_angles(params: RobotParameters, px: np.ndarray, py: np.ndarray
               ) -> tuple[np.ndarray, np.ndarray]:
    """``(q, reachable)``: the joint angles of every arm at the points (one row each, the
    arms' elbow configurations) and whether every arm reaches the point strictly."""
    n = params.n_arms
    q = np.full((px.size, 2 * n), np.nan)
    ok = np.ones(px.size, bool)
    for i, arm in enumerate(params.arms):
        l1, l2 = arm.lengths
        dx, dy = px - arm.base[0], py - arm.base[1]
        rho = np.hypot(dx, dy)
        margin = np.minimum(l1 + l2 - rho, rho - abs(l1 - l2))
        ok &= margin > REACH_MARGIN
        with np.errstate(invalid="ignore", divide="ignore"):
            cos_a = np.clip((l1 * l1 + rho * rho - l2 * l2) / (2.0 * l1 * rho), -1.0, 1.0)
        q1 = np.arctan2(dy, dx) - arm.elbow * np.arccos(cos_a)
        q2 = np.arctan2(dy - l1 * np.sin(q1), dx - l1 * np.cos(q1))
        q[:, 2 * i], q[:, 2 * i + 1] = q1, q2
    return q, ok


def _grid(params: RobotParameters, m: int) -> tuple[np.ndarray, np.ndarray]:
    lo = np.max([np.array(a.base) - sum(a.lengths) for a in params.arms], axis=0)
    hi = np.min([np.array(a.base) + sum(a.lengths) for a in params.arms], axis=0)
    if np.any(hi <= lo):
        raise ParameterError("the arms' workspaces do not overlap: no point is reachable "
                             "by every arm")
    gx, gy = np.meshgrid(np.linspace(lo[0], hi[0], m), np.linspace(lo[1], hi[1], m))
    return gx.ravel(), gy.ravel()


def _batched_cond(mats: np.ndarray) -> np.ndarray:
    out = np.full(mats.shape[0], np.nan)
    good = np.all(np.isfinite(mats), axis=(1, 2))
    if good.any():
        sv = np.linalg.svd(mats[good], compute_uv=False)
        with np.errstate(divide="ignore"):
            out[good] = sv[:, 0] / sv[:, -1]
    return out


def _mapped(fun: Any, n: int, args: list[Any], shape: tuple[int, int]) -> np.ndarray:
    """``fun`` at ``n`` points (first argument one column per point), as (n, rows, cols)."""
    rows, cols = shape
    res = np.array(fun.map(n)(*args)).reshape(rows, n * cols)  # point k: columns k*cols...
    return res.reshape(rows, n, cols).transpose(1, 0, 2)


def _torque_per_force(params: RobotParameters, q: np.ndarray) -> np.ndarray:
    n = params.n_arms
    npts = q.shape[0]
    jac = np.zeros((npts, n, 2, 2))
    for i, arm in enumerate(params.arms):
        l1, l2 = arm.lengths
        q1, q2 = q[:, 2 * i], q[:, 2 * i + 1]
        jac[:, i] = np.stack([np.stack([-l1 * np.sin(q1), -l2 * np.sin(q2)], -1),
                              np.stack([l1 * np.cos(q1), l2 * np.cos(q2)], -1)], -2)
    jc = np.zeros((npts, 2 * (n - 1), 2 * n))
    for i in range(n - 1):
        jc[:, 2 * i: 2 * i + 2, 2 * i: 2 * i + 2] = jac[:, i]
        jc[:, 2 * i: 2 * i + 2, 2 * n - 2:] = -jac[:, n - 1]
    b = np.zeros((2 * n, n))
    b[0::2, :] = np.eye(n)
    je_t = np.zeros((npts, 2 * n, 2))
    je_t[:, 0:2, :] = np.transpose(jac[:, 0], (0, 2, 1))
    u, _, _ = np.linalg.svd(np.transpose(jc, (0, 2, 1)))  # J_c^T: (2n, 2n-2)
    null = u[:, :, 2 * n - 2:]  # its left null space, 2 columns
    nb = np.transpose(null, (0, 2, 1)) @ b  # (2, n)
    nf = np.transpose(null, (0, 2, 1)) @ je_t  # (2, 2)
    tmap = -np.linalg.pinv(nb) @ nf  # (n, 2)
    return np.max(np.linalg.norm(tmap, axis=2), axis=1)


def workspace_atlas(params: RobotParameters | None = None, resolution: int | None = None
                    ) -> Atlas:
    """The atlas of ``params`` (default: robot.md's robot) on a ``resolution`` x
    ``resolution`` grid (default :data:`DEFAULT_RESOLUTION`)."""

    from closedchain.analysis import analyze_robot

    t0 = time.perf_counter()
    params = params or default_parameters()
    m = DEFAULT_RESOLUTION if resolution is None else int(resolution)
    if m < 2:
        raise ParameterError(f"resolution {resolution!r}: at least 2 points per axis")
    px, py = _grid(params, m)
    q, ok = arm_angles(params, px, py)
    n = params.n_arms
    nan = np.full(px.size, np.nan)
    cond_c, cond_d, tpf = nan.copy(), nan.copy(), nan.copy()
    notes: list[str] = []
    idx = np.flatnonzero(ok)
    if idx.size:
        x = np.zeros((idx.size, 4 * n))
        x[:, : 2 * n] = q[idx]
        _, _, fb = analyze_robot(params)
        cond_c[idx] = _cond_coupling(fb, x)
        tpf[idx] = _torque_per_force(params, q[idx])
        cond_d[idx] = _decoupling(params, x, notes)
    return Atlas(params, px, py, ok, cond_c, cond_d, tpf, m, time.perf_counter() - t0, notes)


#: a path point counts as near a singular region where a condition number exceeds this
#: (the health watch stops a run near 1e6; this warns two decades earlier)
PATH_COND_WARN = 1e4


def path_warnings(cl: Any, reference: Any, n: int = 400) -> list[str]:
    """Warnings for a reference path that passes near a singular region: the condition
    numbers of ``J M^-1 J^T`` and of the decoupling matrix at rest at ``n`` points along
    the path (the same measures as the atlas), naming the path segment and ``s``."""

    params = cl.model.params if cl.model is not None else None
    if params is None or reference is None:
        return []
    path = reference.path
    s_grid = np.linspace(0.0, path.length, n)
    pts = path.points(s_grid)
    q, ok = arm_angles(params, pts[:, 0], pts[:, 1])
    if not ok.all():
        return []  # the workspace check names unreachable points itself
    x = np.zeros((n, 4 * params.n_arms))
    x[:, : 2 * params.n_arms] = q
    conds = [("coupling matrix J M^-1 J^T", _cond_coupling(cl.feedback, x))]
    if cl.controller is not None:
        conds.append(("decoupling matrix", _cond_decoupling(cl, x)))
    out = []
    for what, cond in conds:
        if np.isnan(cond).all():  # no finite matrix along the path: the run says why
            continue
        k = int(np.nanargmax(cond))
        if cond[k] > PATH_COND_WARN:
            out.append(f"the path passes near a singular region: the {what} has condition "
                       f"number {cond[k]:.3g} at s = {s_grid[k]:.4g} m (segment "
                       f"{path.segment_of(s_grid[k])}); the run may stop there")
    return out


def _decoupling(params: RobotParameters, x: np.ndarray, notes: list[str]) -> np.ndarray:

    from closedchain.errors import ClosedChainError
    from closedchain.simulation.simulate import build_closed_loop, robot_outputs

    try:
        cl = build_closed_loop(params, controller_outputs=robot_outputs(params))
    except ClosedChainError as exc:
        notes.append(f"cond_decoupling not available: {exc}")
        return np.full(x.shape[0], math.nan)
    return _cond_decoupling(cl, x)


def _cond_coupling(fb: Any, x: np.ndarray) -> np.ndarray:
    """cond(J M^-1 J^T) at the states ``x`` (one row each)."""
    s = fb.system
    return _batched_cond(_mapped(fb.mb1_function, x.shape[0], [x.T, s.p_value],
                                 fb.MB1.shape))


def _cond_decoupling(cl: Any, x: np.ndarray) -> np.ndarray:
    """cond(decoupling matrix) at the states ``x`` (one row each), reference vector 0."""
    fb, lin = cl.feedback, cl.controller
    assert lin is not None
    w = np.zeros((lin.w.numel(), x.shape[0]))
    return _batched_cond(_mapped(lin.decoupling_function, x.shape[0],
                                 [x.T, w, fb.system.p_value, fb.alpha_value,
                                  lin.kappa_value], lin.D.shape))
