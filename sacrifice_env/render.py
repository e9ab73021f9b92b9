"""Frames of the PettingZoo env: ``render_mode="rgb_array"`` and ``"human"``.

Spatial configs draw the unrolled cylinder (arc length across, height up), each robot a
disc coloured by its state, and a line between every pair in line of sight. Well-mixed
configs have no positions: the robots are drawn on a ring, in index order. Drawn with
matplotlib's object API on an Agg canvas, so rgb_array needs no display.
"""

from __future__ import annotations

import numpy as np

from . import geometry
from .core import AgentState

COLOURS = {
    AgentState.DR_NotLost: "#2e7d32",
    AgentState.DR_Lost: "#c62828",
    AgentState.PL_dagger: "#f9a825",
    AgentState.PL: "#1565c0",
}
FAILED = "#9e9e9e"  # a robot that failed for good, drawn as a cross
SIZE = (6.4, 3.6)  # inches; at DPI, a 640 x 360 frame
DPI = 100


def working_fraction(code, failed) -> float:
    """Pi/N of one swarm: the share of robots that are not-lost DRs and have not failed
    (a failed robot does no work, whatever state it keeps)."""
    return sum(c == AgentState.DR_NotLost and not f for c, f in zip(code, failed)) / len(code)


def frame(
    config,
    code: list[int],
    t: float,
    positions: np.ndarray | None = None,
    visible: np.ndarray | None = None,
    failed: list[bool] | None = None,
) -> np.ndarray:
    """One (H, W, 3) uint8 frame of a swarm: ``code`` the N AgentState codes; for spatial
    configs ``positions`` (N, 3) sensor positions in metres and ``visible`` (N, N) bool;
    ``failed`` the N robots' failure flags where the config has failures (grey crosses)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib.patches import Patch

    fig = Figure(figsize=SIZE, dpi=DPI)
    canvas = FigureCanvasAgg(fig)
    ax = fig.add_axes((0.08, 0.16, 0.9, 0.74))
    N = len(code)
    failed = np.zeros(N, dtype=bool) if failed is None else np.asarray(failed, dtype=bool)
    colours = np.array([FAILED if f else COLOURS[AgentState(c)] for c, f in zip(code, failed)])

    def robots(xs, ys, **style):
        # working robots as discs, failed ones as crosses (a marker is one per scatter call)
        for marker, which in (("o", ~failed), ("X", failed)):
            if which.any():
                ax.scatter(xs[which], ys[which], c=colours[which], marker=marker,
                           edgecolors="k", linewidths=0.5, **style)
    if positions is not None:
        data = config.trajectory_data
        x = geometry.arc_length(positions, data.radius)
        y = positions[:, 2]
        width = 2 * np.pi * data.radius
        if visible is not None:
            for i, j in zip(*np.nonzero(np.triu(visible, 1))):
                if failed[i] or failed[j]:  # a failed robot meets no one
                    continue
                # a link across the seam is drawn the short way round
                xi, xj = x[i], x[j]
                if abs(xi - xj) > width / 2:
                    xj = xj + width if xj < xi else xj - width
                ax.plot([xi, xj], [y[i], y[j]], color="#777777", lw=0.8, zorder=1)
        robots(x, y, s=60, zorder=2)
        for i in range(N):
            ax.annotate(str(i), (x[i], y[i]), xytext=(4, 4), textcoords="offset points", fontsize=7)
        ax.set_xlim(0, width)
        ax.set_ylim(0, data.height)
        ax.set_xlabel("arc length (m)", fontsize=8)
        ax.set_ylabel("height (m)", fontsize=8)
    else:
        angle = 2 * np.pi * np.arange(N) / N
        robots(np.cos(angle), np.sin(angle), s=max(10, 3000 / N))
        ax.set_aspect("equal")
        ax.set_axis_off()
    ax.tick_params(labelsize=7)
    productive = working_fraction(code, failed)
    ax.set_title(f"{config.preset or 'custom'}   t = {t:7.2f} s   Pi/N = {productive:.2f}", fontsize=9)
    handles = [Patch(color=COLOURS[s], label=s.name) for s in AgentState]
    if failed.any():
        handles.append(Patch(color=FAILED, label="failed"))
    fig.legend(handles=handles, loc="lower center", ncol=len(handles), fontsize=7,
               frameon=False)
    canvas.draw()
    return np.asarray(canvas.buffer_rgba())[..., :3].copy()


class Window:
    """``render_mode="human"``: shows frames in a matplotlib window, at most ``fps`` a second."""

    def __init__(self, fps: float) -> None:
        self._fps = fps
        self._fig = None
        self._image = None

    def show(self, image: np.ndarray) -> None:
        import matplotlib.pyplot as plt

        if self._fig is None:
            plt.ion()
            self._fig, ax = plt.subplots(figsize=SIZE, dpi=DPI)
            ax.set_axis_off()
            self._fig.subplots_adjust(0, 0, 1, 1)
            self._image = ax.imshow(image)
        else:
            self._image.set_data(image)
        self._fig.canvas.draw_idle()
        plt.pause(1.0 / self._fps)

    def close(self) -> None:
        if self._fig is not None:
            import matplotlib.pyplot as plt

            plt.close(self._fig)
            self._fig = None
