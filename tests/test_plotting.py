"""The figures of the scripts read as paper figures (issue 13): every axis names its quantity and unit,
legends lie outside the data, the sides keep their palette colours and names, trajectory panels show the
whole world box with a margin, and the default dpi gives images of the expected size. In-process, on the
small synthetic inputs of tests/test_evaluate.py and tests/test_replay.py."""

from __future__ import annotations

import copy
import io
import re
import struct

import numpy as np
import pytest
import torch
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.colors import to_hex
from matplotlib.container import BarContainer
from matplotlib.figure import Figure
from matplotlib.legend import Legend
from matplotlib.text import Text
from matplotlib.transforms import Bbox
from test_evaluate import _sim, _size, _trials, _two_step_policy
from test_replay import sim_ekf, simulate_log

from torchslam.config import evaluate as eval_schema
from torchslam.evaluation import PAPER_METRICS, WIN_METRICS, evaluate
from torchslam.plotting.evaluation import episode_pair, plot_noise_sweep, plot_summary, plot_sweep
from torchslam.plotting.replay import plot_replay
from torchslam.plotting.style import DPI, OKABE_ITO, SIDE_COLORS, TICK_PT
from torchslam.plotting.trajectories import plot_episode_pairs
from torchslam.replay import replay

UNIT = re.compile(r"\[[^\]]+\]")  # "[m]", "[m$^2$ + rad$^2$]", "[-]"


@pytest.fixture(scope="module")
def evaluation():
    """Three sides on 4 trials x 2 legs of a world with enough landmarks that some get mapped."""
    cfg, sim = _sim(num_landmarks=30)
    trials = _trials(cfg, 4, 2, window=2)
    pol = _two_step_policy()
    results, s = evaluate(
        sim,
        {"rl": pol, "baseline": pol, "hand": None},
        trials,
        num_legs=2,
        noise_seed=1,
        world_size=_size(cfg),
        record=True,
        pairs=(("rl", "hand"), ("rl", "baseline")),
    )
    s["config"] = {"effective": eval_schema.as_plain(cfg)}
    return trials, results, s, _size(cfg)


def _noise_rows(s: dict) -> list[dict]:
    rows = []
    for st in (0.05, 0.1):
        for sth in (0.05, 0.2):
            r = copy.deepcopy(s)
            r["config"]["effective"]["noise"] = dict(
                r["config"]["effective"]["noise"], sigma_trans=st, sigma_theta=sth
            )
            rows.append(r)
    return rows


@pytest.fixture(scope="module")
def figures(evaluation) -> dict[str, Figure]:
    """Every figure the scripts write, built as their callers build them."""
    trials, results, s, size = evaluation
    ep = [episode_pair(trials, results, b, landmark_ellipses=True) for b in range(2)]
    log = simulate_log(5, T=120)
    with torch.inference_mode():
        rep = replay(log, sim_ekf())
    figs = {
        # train/evaluate.py
        "summary": plot_summary(s, sides=["rl", "baseline", "hand"], labels=["learned", "baseline", "hand"]),
        "example_trial": plot_episode_pairs(
            [ep[0]], size=size, titles=("learned (trial 0)", "hand"), ellipse_every=8
        ),
        # train/psdp.py
        "examples": plot_episode_pairs(ep, size=size, ellipse_every=8),
        # train/figures.py: summary (Fig. 5), c6, fig3
        "fig5": plot_summary(s, sides=["rl", "hand"], labels=["learned", "hand"], comparison=None, title=""),
        "c6": plot_summary(s, sides=["rl", "baseline", "hand"], comparison="rl_vs_baseline"),
        "fig3": plot_sweep(
            [5, 10, 20],
            [s, s, s],
            xlabel="number of landmarks",
            labels=("learned", "hand"),
            metrics=("pose_trace", "map_trace", "map_sse"),
            title="Fig. 3: one-step policy vs hand controller",
        ),
        # train/sweep_c3.py
        "noise_sweep": plot_noise_sweep(_noise_rows(s)),
        # train/replay.py
        "replay": plot_replay(log, rep, title="npz: sim.npz"),
    }
    for fig in figs.values():
        fig.canvas.draw()  # lays the figures out once: the tests read the window extents of that layout
    return figs


def _visible_axes(fig: Figure) -> list[Axes]:
    return [ax for ax in fig.get_axes() if ax.get_visible()]


def _legends(fig: Figure) -> list[Legend]:
    return [a for a in fig.findobj(Legend) if a.get_visible()]


def _texts(fig: Figure) -> list[Text]:
    """Every text matplotlib draws (not the labels of ticks beyond the axis limits, which it skips)."""
    skipped = set()
    for ax in fig.get_axes():
        for axis in (ax.xaxis, ax.yaxis):
            lo, hi = sorted(axis.get_view_interval())
            for tick in axis.get_major_ticks() + axis.get_minor_ticks():
                if not lo - 1e-9 * (hi - lo) <= tick.get_loc() <= hi + 1e-9 * (hi - lo):
                    skipped |= {id(tick.label1), id(tick.label2)}
    return [t for t in fig.findobj(Text) if t.get_visible() and t.get_text().strip() and id(t) not in skipped]


def _bars(ax: Axes) -> BarContainer:
    return next(c for c in ax.containers if isinstance(c, BarContainer))


def _png_size(fig: Figure, dpi: float | None) -> tuple[int, int]:
    buf = io.BytesIO()
    kw = {"pil_kwargs": {"compress_level": 1}} | ({} if dpi is None else {"dpi": dpi})
    fig.savefig(buf, format="png", **kw)
    data = buf.getvalue()
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    return struct.unpack(">II", data[16:24])


def test_every_axis_names_its_quantity_and_unit(figures):
    for name, fig in figures.items():
        for ax in _visible_axes(fig):
            for label in (ax.get_xlabel(), ax.get_ylabel()):
                assert label.strip() and UNIT.search(label), f"{name}: axis label {label!r} has no [unit]"


def test_legends_lie_outside_the_data(figures):
    for name, fig in figures.items():
        legends = _legends(fig)
        assert legends, f"{name}: no legend"
        for leg in legends:
            box = leg.get_window_extent()
            for ax in _visible_axes(fig):
                hit = Bbox.intersection(box, ax.bbox)
                assert hit is None or min(hit.width, hit.height) < 1.0, (
                    f"{name}: legend {[t.get_text() for t in leg.get_texts()]} covers the data of "
                    f"{ax.get_ylabel()!r}"
                )


def test_text_is_readable_and_inside_the_canvas(figures):
    for name, fig in figures.items():
        canvas = fig.bbox.padded(1.0)
        for t in _texts(fig):
            assert t.get_fontsize() >= TICK_PT >= 8, f"{name}: {t.get_text()!r} at {t.get_fontsize()} pt"
            box = t.get_window_extent()
            assert canvas.containsx(box.x0) and canvas.containsx(box.x1), f"{name}: {t.get_text()!r} clipped"
            assert canvas.containsy(box.y0) and canvas.containsy(box.y1), f"{name}: {t.get_text()!r} clipped"


def test_one_naming_learned_hand_baseline(figures, evaluation):
    _, _, s, _ = evaluation
    # a caller's "rl" (train/evaluate.py without a checkpoint labels its side "hand (as rl)") is renamed
    figures = {**figures, "as_rl": plot_summary(s, labels=["hand (as rl)", "hand"], comparison="rl_vs_hand")}
    for name, fig in figures.items():
        words = " ".join(t.get_text() for t in _texts(fig))
        assert not re.search(r"\brl\b|_vs_", words), f"{name}: {words}"
    for name in ("summary", "c6", "fig3", "example_trial"):
        entries = " ".join(t.get_text() for leg in _legends(figures[name]) for t in leg.get_texts())
        assert "learned" in entries and "hand" in entries, (name, entries)
    assert "baseline" in " ".join(t.get_text() for t in _legends(figures["c6"])[0].get_texts())


def test_sides_keep_their_palette_colours(figures):
    assert set(SIDE_COLORS.values()) <= set(OKABE_ITO.values())
    assert len(set(SIDE_COLORS.values())) == 3
    learned, hand, baseline = (SIDE_COLORS[k].lower() for k in ("learned", "hand", "baseline"))
    # bar charts: the bars of each side, in every metric panel
    for name in ("summary", "c6"):
        for ax in _visible_axes(figures[name])[: len(PAPER_METRICS)]:
            colours = [to_hex(p.get_facecolor()) for p in _bars(ax).patches]
            assert colours == [learned, baseline, hand], (name, colours)
    # the win-rate bars are those of the comparison's first side (learned)
    win = _visible_axes(figures["c6"])[-1]
    assert {to_hex(p.get_facecolor()) for p in _bars(win).patches} == {learned}
    # lines against the swept parameter
    for name in ("fig3", "noise_sweep"):
        colours = {to_hex(line.get_color()) for ax in _visible_axes(figures[name]) for line in ax.lines}
        assert {learned, hand} <= colours, (name, colours)
    fig3_metric_axes = _visible_axes(figures["fig3"])[:3]
    assert all(
        {to_hex(line.get_color()) for line in ax.lines if line.get_marker() not in ("None", "", None)}
        == {learned, hand}
        for ax in fig3_metric_axes
    )
    # trajectories: the true path of each column in its side's colour
    for ax, colour in zip(_visible_axes(figures["examples"]), (learned, hand, learned, hand)):
        paths = [line for line in ax.lines if line.get_label().startswith("true path")]
        assert [to_hex(line.get_color()) for line in paths] == [colour]


def test_error_bars_and_the_half_line_are_explained(figures):
    for name in ("summary", "fig5", "c6", "fig3", "noise_sweep"):
        leg = _legends(figures[name])[0]
        text = (
            leg.get_title().get_text().replace("\n", " ")
            + " "
            + " ".join(t.get_text() for t in leg.get_texts())
        )
        assert "standard error of the mean over" in text, (name, text)
        if name != "noise_sweep":
            assert "0.5: no difference" in text, (name, text)
    assert "over the 4 trials" in _legends(figures["summary"])[0].get_title().get_text().replace("\n", " ")


def test_win_rate_values_sit_above_their_error_bars(figures, evaluation):
    _, _, s, _ = evaluation
    for name, comparison in (("summary", "rl_vs_hand"), ("c6", "rl_vs_baseline")):
        ax = _visible_axes(figures[name])[-1]
        c = s["comparisons"][comparison]
        labels = [t for t in ax.texts if t.get_text()]
        assert [t.get_text() for t in labels] == [f"{c['win_rate'][m]:.2f}" for m in WIN_METRICS]
        for i, (t, m) in enumerate(zip(labels, WIN_METRICS)):
            cap = ax.transData.transform((i, c["win_rate"][m] + c["win_rate_sem"][m]))[1]
            assert t.get_window_extent().y0 >= cap, (name, m)
            assert t.get_window_extent().y1 <= ax.bbox.y1, (name, m)


def test_covariance_ellipses_are_in_the_legend(figures):
    for name in ("example_trial", "examples"):
        entries = [t.get_text() for t in _legends(figures[name])[0].get_texts()]
        assert "pose 2-sigma ellipse (every 8 steps)" in entries and "landmark 2-sigma ellipse" in entries
    assert "landmark 2-sigma ellipse" in [t.get_text() for t in _legends(figures["replay"])[0].get_texts()]


def test_trajectory_panels_show_the_world_box_with_a_margin(figures, evaluation):
    trials, results, _, size = evaluation
    for name in ("example_trial", "examples"):
        for ax in _visible_axes(figures[name]):
            for lo, hi in (ax.get_xlim(), ax.get_ylim()):
                assert lo <= -0.02 * size and hi >= 1.02 * size, (name, lo, hi)
            for line in ax.lines:
                xy = line.get_xydata()
                if len(xy):  # every path, landmark and waypoint inside the axes
                    assert ax.get_xlim()[0] < xy[:, 0].min() and xy[:, 0].max() < ax.get_xlim()[1]
                    assert ax.get_ylim()[0] < xy[:, 1].min() and xy[:, 1].max() < ax.get_ylim()[1]
            assert ax.get_xlabel() == "x [m]" and ax.get_ylabel() == "y [m]"
    # a path that leaves the world box widens the axes instead of being clipped
    ep = episode_pair(trials, results, 0)
    ep["hand"]["true"] = ep["hand"]["true"].copy()
    ep["hand"]["true"][-1, :2] = (-0.1 * size, 1.1 * size)
    ax = plot_episode_pairs([ep], size=size).get_axes()[1]
    assert ax.get_xlim()[0] < -0.1 * size and ax.get_ylim()[1] > 1.1 * size


def test_default_dpi_gives_large_images(figures):
    assert eval_schema.PlotConfig().dpi >= 150 and DPI >= 150
    for name, fig in figures.items():
        assert isinstance(fig.canvas, FigureCanvasAgg)
        w_in, h_in = fig.get_size_inches()
        for dpi in {eval_schema.PlotConfig().dpi, None}:  # plot.dpi, and savefig without a dpi (DPI)
            w, h = _png_size(fig, dpi)
            want = dpi or DPI
            assert w >= int(w_in * want) - 1 and h >= int(h_in * want) - 1, (name, dpi, w, h)
        assert min(w_in, h_in) * 150 >= 600, name


def test_an_old_metrics_file_with_nan_map_values_still_plots(evaluation):
    _, _, s, _ = evaluation
    old = copy.deepcopy(s)
    for side in ("rl", "hand"):
        old[side]["map_trace"] = float("nan")
    old["comparisons"]["rl_vs_hand"]["win_rate"]["map_trace"] = float("nan")
    fig = plot_summary(old, comparison="rl_vs_hand")
    assert _png_size(fig, 40)[0] > 0
    assert np.isnan(old["comparisons"]["rl_vs_hand"]["win_rate"]["map_trace"])
