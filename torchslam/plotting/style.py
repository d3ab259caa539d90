"""The house style of every figure: one colour-blind-safe palette, one naming, readable font sizes.

Colours are Okabe & Ito's (2008) eight, safe for the common colour-vision deficiencies. The sides of an
evaluation keep their colours in every figure: learned blue, hand vermillion, baseline bluish green; the
rest of the palette draws what is not a side. Names: the code's side ``rl`` is "learned" on every figure,
``hand`` is "hand", a second checkpoint ``baseline`` is "baseline". Font sizes are in points at the saved
size (at least 8). Figures are built on matplotlib's object API with the Agg canvas (no pyplot state, no
display needed).
"""

from __future__ import annotations

import re

from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.legend_handler import HandlerPatch
from matplotlib.patches import Ellipse, FancyArrow

OKABE_ITO = {
    "black": "#000000",
    "orange": "#E69F00",
    "sky_blue": "#56B4E9",
    "bluish_green": "#009E73",
    "yellow": "#F0E442",
    "blue": "#0072B2",
    "vermillion": "#D55E00",
    "reddish_purple": "#CC79A7",
}
SIDE_COLORS = {
    "learned": OKABE_ITO["blue"],
    "hand": OKABE_ITO["vermillion"],
    "baseline": OKABE_ITO["bluish_green"],
}
SIDE_MARKERS = {"learned": "o", "hand": "s", "baseline": "^"}  # [-] tell the sides apart in grey too
OTHER_COLORS = (  # lines that are not sides (win rates of several metrics, noise levels, ...)
    OKABE_ITO["orange"],
    OKABE_ITO["sky_blue"],
    OKABE_ITO["reddish_purple"],
    OKABE_ITO["black"],
    OKABE_ITO["yellow"],
)
OTHER_MARKERS = ("D", "v", "P", "X", "*")

TITLE_PT = 10.0  # [pt] axes titles and the figure title
LABEL_PT = 9.0  # [pt] axis labels
TICK_PT = 8.0  # [pt] tick labels, legends, captions, annotations: the smallest text of a figure
DPI = 150  # [dots/inch] a figure's own dpi (savefig without ``dpi``, TensorBoard images)

_NAMES = {"rl": "learned", "learned": "learned", "hand": "hand", "baseline": "baseline"}


def side_name(side: str) -> str:
    """The figure name of a side key: ``rl`` -> ``learned``; other keys pass unchanged."""
    return _NAMES.get(side, side)


def display(text: str) -> str:
    """Free text (a label or title from a caller) in the figures' naming: the word ``rl`` -> ``learned``,
    a comparison key ``a_vs_b`` -> ``a vs b``."""
    text = re.sub(r"\b(\w+)_vs_(\w+)\b", r"\1 vs \2", text)
    return re.sub(r"\brl\b", "learned", text)


def side_color(side: str, index: int = 0) -> str:
    """The palette colour of a side key or name; an unknown side gets ``OTHER_COLORS[index]``."""
    return SIDE_COLORS.get(side_name(side), OTHER_COLORS[index % len(OTHER_COLORS)])


def side_marker(side: str, index: int = 0) -> str:
    return SIDE_MARKERS.get(side_name(side), OTHER_MARKERS[index % len(OTHER_MARKERS)])


def new_figure(width: float, height: float, layout: str = "constrained") -> Figure:
    """A ``width x height`` inch figure on an Agg canvas at :data:`DPI`; ``layout="compressed"`` for
    panels of a fixed aspect ratio (maps)."""
    fig = Figure(figsize=(width, height), dpi=DPI, layout=layout)
    FigureCanvasAgg(fig)
    return fig


def style_axes(ax: Axes, *, xlabel: str, ylabel: str, title: str = "", grid: bool = True) -> None:
    """Label ``ax`` (quantity and unit on both axes) at the house font sizes."""
    ax.set_xlabel(xlabel, fontsize=LABEL_PT)
    ax.set_ylabel(ylabel, fontsize=LABEL_PT)
    if title:
        ax.set_title(title, fontsize=TITLE_PT)
    ax.tick_params(labelsize=TICK_PT)
    if grid:
        ax.grid(alpha=0.3, lw=0.6)
        ax.set_axisbelow(True)


def with_unit(label: str) -> str:
    """``label`` with a unit: a label without ``[...]`` (a count, a ratio) gets ``[-]``."""
    return label if re.search(r"\[.+\]", label) else f"{label} [-]"


class HandlerEllipse(HandlerPatch):
    """Legend key of an :class:`~matplotlib.patches.Ellipse`: an ellipse filling the key box."""

    def create_artists(self, legend, orig_handle, xdescent, ydescent, width, height, fontsize, trans):
        e = Ellipse((0.5 * width - xdescent, 0.5 * height - ydescent), 0.9 * width, 1.1 * height)
        self.update_prop(e, orig_handle, legend)
        e.set_transform(trans)
        return [e]


class HandlerArrow(HandlerPatch):
    """Legend key of a :class:`~matplotlib.patches.FancyArrow`: a small arrow pointing right."""

    def create_artists(self, legend, orig_handle, xdescent, ydescent, width, height, fontsize, trans):
        y = 0.5 * height - ydescent
        a = FancyArrow(
            -xdescent, y, width, 0, width=0.25 * height, head_width=0.8 * height, head_length=0.35 * width,
            length_includes_head=True,
        )  # fmt: skip
        self.update_prop(a, orig_handle, legend)
        a.set_transform(trans)
        return [a]


HANDLER_MAP = {Ellipse: HandlerEllipse(), FancyArrow: HandlerArrow()}
