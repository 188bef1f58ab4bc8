"""Figures of driving styles as PNG bytes (for the CLI and for an HTTP endpoint alike).

Uses matplotlib's object API on the Agg canvas, not pyplot: no global figure state, so it is
safe to call from server threads and needs no display.
"""

from __future__ import annotations

import io
import math
from collections.abc import Sequence

import numpy as np
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.colors import PowerNorm
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Rectangle

from metafollower.style import SPACING_LEVELS, StyleProfile, level_intervals

# Short forms of the paper's level names, for tick labels.
ACCEL_SHORT = (
    "Aggressive\ndecel.",
    "Gentle\ndecel.",
    "Keeping",
    "Gentle\naccel.",
    "Aggressive\naccel.",
)
RELSPEED_SHORT = ("Aggressive\nneg.", "Gentle\nneg.", "Keeping", "Gentle\npos.", "Aggressive\npos.")
# The paper's colours for the dominant modes: orange close, purple normal, black long gap.
LEVEL_COLOURS = ("tab:orange", "tab:purple", "black")
LEVEL_MARKERS = ("o", "s", "^")
X_LABEL = "relative speed Δv = follower − leader [m/s] (> 0: closing in)"
Y_LABEL = "acceleration [m/s²]"


def _interval_text(lo: float | None, hi: float | None) -> str:
    if lo is None:
        return f"< {hi:.2f}"
    if hi is None:
        return f"≥ {lo:.2f}"
    return f"[{lo:.2f}, {hi:.2f})"


def _tick_labels(short: Sequence[str], edges: Sequence[float]) -> list[str]:
    return [
        f"{name}\n{_interval_text(lo, hi)}"
        for name, (lo, hi) in zip(short, level_intervals(edges), strict=True)
    ]


def _png(fig: Figure, dpi: int) -> bytes:
    FigureCanvasAgg(fig)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi)
    return buf.getvalue()


def _level_title(profile: StyleProfile, level: int) -> str:
    lo, hi = level_intervals(profile.thresholds.spacing)[level]
    n = int(profile.level_samples[level])
    share = 100 * n / profile.n_samples
    return (
        f"{SPACING_LEVELS[level]}: spacing {_interval_text(lo, hi)} m\n{n} samples ({share:.1f} %)"
    )


def _draw_matrix(ax: Axes, matrix: np.ndarray | None, vmax: float):
    """One heat map with percentages in the cells; an empty level as a hatched 'no samples'."""
    if matrix is None:
        ax.add_patch(Rectangle((-0.5, -0.5), 5, 5, facecolor="0.85", hatch="//", edgecolor="0.6"))
        ax.text(2, 2, "no samples", ha="center", va="center", fontsize=12)
        ax.set_xlim(-0.5, 4.5)
        ax.set_ylim(-0.5, 4.5)
        return None
    # Square-root colour scale: a dominant cell would otherwise leave every other cell black.
    norm = PowerNorm(0.5, vmin=0.0, vmax=vmax)
    image = ax.imshow(matrix, cmap="gray", norm=norm, origin="lower", aspect="auto")
    for (a, r), p in np.ndenumerate(matrix):
        colour = "black" if norm(p) > 0.6 else "white"
        ax.text(r, a, f"{100 * p:.1f}", ha="center", va="center", fontsize=8, color=colour)
    return image


def profile_png(profile: StyleProfile, *, dpi: int = 80) -> bytes:
    """The three heat maps (close, normal, long gap) of one driver, as the paper's figure.

    Rows are acceleration levels (deceleration at the bottom), columns relative-speed levels;
    cells show P(acceleration, relative speed | spacing level) in %, one colour scale for all.
    """
    t = profile.thresholds
    matrices = [profile.matrix(i) for i in range(len(SPACING_LEVELS))]
    vmax = max(float(m.max()) for m in matrices if m is not None)
    fig = Figure(figsize=(16, 5.6), layout="constrained")
    axes = fig.subplots(1, 3, sharey=True)
    image = None
    for level, (ax, m) in enumerate(zip(axes, matrices, strict=True)):
        image = _draw_matrix(ax, m, vmax) or image
        ax.set_title(_level_title(profile, level), fontsize=10, color=LEVEL_COLOURS[level])
        ax.set_xticks(range(5), _tick_labels(RELSPEED_SHORT, t.relative_speed), fontsize=7)
        ax.set_yticks(range(5), _tick_labels(ACCEL_SHORT, t.accel), fontsize=7)
        ax.set_xlabel(X_LABEL, fontsize=8)
    axes[0].set_ylabel(Y_LABEL)
    if image is not None:
        label = "probability within the spacing level (square-root scale)"
        fig.colorbar(image, ax=list(axes), label=label, shrink=0.9)
    fig.suptitle(
        f"{profile.driver_id}: {profile.n_events} events, {profile.n_samples} samples "
        f"(thresholds: {t.source}); cells: % of the spacing level's samples",
        fontsize=11,
    )
    return _png(fig, dpi)


def _grid_shape(n: int, columns: int) -> tuple[int, int]:
    cols = max(1, min(n, columns))
    return math.ceil(n / cols), cols


def _draw_dominant(ax: Axes, profile: StyleProfile) -> None:
    """A 5 × 5 grid with one marker per spacing level, side by side so they never overlap."""
    ax.set_xlim(-0.5, 4.5)
    ax.set_ylim(-0.5, 4.5)
    ax.set_xticks(np.arange(-0.5, 5, 1), minor=True)
    ax.set_yticks(np.arange(-0.5, 5, 1), minor=True)
    ax.grid(which="minor", color="0.8", linewidth=0.8)
    ax.tick_params(which="minor", length=0)
    missing = []
    for level, offset in zip(range(len(SPACING_LEVELS)), (-0.28, 0.0, 0.28), strict=True):
        dom = profile.dominant(level)
        if dom is None:
            missing.append(SPACING_LEVELS[level].lower())
            continue
        x, y = dom.relative_speed_level + offset, dom.accel_level
        ax.scatter(x, y + 0.08, s=70, c=LEVEL_COLOURS[level], marker=LEVEL_MARKERS[level])
        ax.text(x, y - 0.3, f"{100 * dom.probability:.0f}", ha="center", fontsize=6)
    title = f"{profile.driver_id} ({profile.n_events} ev.)"
    if missing:
        title += "\nno " + ", ".join(missing)
    ax.set_title(title, fontsize=8)


def dominant_modes_png(
    profiles: Sequence[StyleProfile], *, columns: int = 5, dpi: int = 80
) -> bytes:
    """Every driver's dominant mode per spacing level, as the paper's "representative patterns".

    One small 5 × 5 (acceleration × relative speed) grid per driver; orange circle = close gap,
    purple square = normal gap, black triangle = long gap; the number below is its probability
    (%) within its spacing level.
    """
    if not profiles:
        raise ValueError("dominant modes figure: no profiles")
    t = profiles[0].thresholds
    rows, cols = _grid_shape(len(profiles), columns)
    fig = Figure(figsize=(2.3 * cols + 0.8, 2.25 * rows + 1.2), layout="constrained")
    axes = np.atleast_2d(fig.subplots(rows, cols, squeeze=False))
    for i, ax in enumerate(axes.flat):
        if i >= len(profiles):
            ax.set_visible(False)
            continue
        _draw_dominant(ax, profiles[i])
        has_axes_below = i + cols < len(profiles)
        ax.set_xticks(range(5), [] if has_axes_below else RELSPEED_SHORT, fontsize=6)
        ax.set_yticks(range(5), ACCEL_SHORT if i % cols == 0 else [], fontsize=6)
    fig.supxlabel(X_LABEL, fontsize=9)
    fig.supylabel(Y_LABEL, fontsize=9)
    handles = [
        Line2D([], [], color=c, marker=m, linestyle="", markersize=8, label=f"{name} dominant mode")
        for c, m, name in zip(LEVEL_COLOURS, LEVEL_MARKERS, SPACING_LEVELS, strict=True)
    ]
    title = (
        f"Dominant car-following modes per spacing level (thresholds: {t.source}); "
        "number = its probability (%) within the spacing level"
    )
    # The legend carries the title: a suptitle and an "outside" legend would overlap.
    fig.legend(handles=handles, loc="outside upper center", ncols=3, fontsize=9, title=title)
    return _png(fig, dpi)
