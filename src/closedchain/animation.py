"""An animation of the robot (GIF), drawn with matplotlib and written with Pillow."""

from __future__ import annotations

import io
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from closedchain.simulation.results import SimulationResult

import numpy as np

from closedchain.cache import write_atomic


def animate(result: SimulationResult, path: str | Path, *, fps: int = 20,
            duration: float | None = None, size: float = 4.5) -> Path:
    """Write a GIF of the robot moving (real time, ``fps`` frames per second)."""
    from PIL import Image

    from closedchain.plotting import _plt, draw_robot

    plt = _plt()
    t = result.t
    t_end = float(t[-1]) if duration is None else min(duration, float(t[-1]))
    frames_t = np.arange(0.0, t_end + 1e-12, 1.0 / fps)
    bases = np.array([a.base for a in result.params.arms])
    reach = max(sum(a.lengths) for a in result.params.arms)
    lo = bases.min(axis=0) - 0.15 * reach
    hi = bases.max(axis=0) + 0.15 * reach
    images = []
    fig, ax = plt.subplots(figsize=(size, size))
    for tk in frames_t:
        i = int(np.argmin(np.abs(t - tk)))
        ax.clear()
        if result.reference is not None:
            ax.plot(result.reference[:, 0], result.reference[:, 1], "k--", lw=0.8)
        ax.plot(result.tcp[: i + 1, 0], result.tcp[: i + 1, 1], "r-", lw=0.8)
        draw_robot(ax, result.params, result.q[i])
        ax.set_xlim(lo[0], hi[0])
        ax.set_ylim(lo[1], hi[1])
        ax.set_aspect("equal")
        ax.set_title(f"t = {t[i]:.2f} s")
        buf = io.BytesIO()
        fig.savefig(buf, format="png", dpi=60)
        buf.seek(0)
        images.append(Image.open(buf).convert("P", palette=Image.Palette.ADAPTIVE))
    plt.close(fig)
    out = io.BytesIO()
    images[0].save(out, format="GIF", save_all=True, append_images=images[1:],
                   duration=int(1000 / fps), loop=0)
    path = Path(path)
    write_atomic(path, out.getvalue())
    return path
