"""A sweep's table as a figure: chosen columns against the swept key (``train/aggregate.py``)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from matplotlib.figure import Figure

from .style import OTHER_COLORS, OTHER_MARKERS, TICK_PT, new_figure, style_axes, with_unit


def plot_sweep_table(
    rows: Sequence[dict[str, Any]], x: str, metrics: Sequence[str], *, title: str = ""
) -> Figure:
    """One line per metric column against the swept key ``x`` (numeric values sorted, others in job
    order), a point per job; the legend to the right of the data. Returns the figure."""
    fig = new_figure(6.4, 4.0)
    ax = fig.add_subplot()
    try:
        order = sorted(range(len(rows)), key=lambda i: float(rows[i][x]))
        xs = [float(rows[i][x]) for i in order]
    except (TypeError, ValueError):
        order, xs = list(range(len(rows))), list(range(len(rows)))
        ax.set_xticks(xs, [str(rows[i][x]) for i in order], rotation=30, ha="right")
    for k, m in enumerate(metrics):
        pts = [(a, rows[i][m]) for a, i in zip(xs, order) if isinstance(rows[i].get(m), (int, float))]
        if pts:
            c, mk = OTHER_COLORS[k % len(OTHER_COLORS)], OTHER_MARKERS[k % len(OTHER_MARKERS)]
            ax.plot(*zip(*pts), marker=mk, color=c, label=m)
    unit = "[-]" if all(m.startswith(("win_rate", "step_")) for m in metrics) else "(see the legend)"
    style_axes(ax, xlabel=with_unit(x), ylabel=f"value of the column {unit}", title=title)
    ax.legend(loc="upper left", bbox_to_anchor=(1.02, 1.0), fontsize=TICK_PT, frameon=False)
    return fig
