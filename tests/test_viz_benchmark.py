"""Benchmark report figures (CMC, ROC, DET, rank-1 breakdown): what is drawn, where, files, and bad input."""

from __future__ import annotations

import numpy as np
import pytest
from matplotlib.container import BarContainer, ErrorbarContainer
from PIL import Image
from scipy.stats import norm

from tprl import viz

DPI = 40
EXPRESSIONS = ("AN", "DI", "FE", "HA", "SA", "SU")


def _cmc(rng, depth=12):
    """A non-decreasing CMC curve of ``depth`` ranks ending at 1."""
    steps = rng.uniform(0.0, 1.0, depth)
    return np.minimum(1.0, rng.uniform(0.4, 0.8) + np.cumsum(steps) / steps.sum() * 0.6)


def _errorbars(ax):
    return [c for c in ax.containers if isinstance(c, ErrorbarContainer)]


def _bars(ax):
    return [c for c in ax.containers if isinstance(c, BarContainer)]


def _segments(errorbar):
    """The (x, lo, hi) of each vertical error bar of a container."""
    (bars,) = errorbar.lines[2]
    return [(s[0, 0], min(s[:, 1]), max(s[:, 1])) for s in map(np.asarray, bars.get_segments())]


# --- CMC ----------------------------------------------------------------------------


def test_cmc_draws_one_line_per_curve_at_ranks_one_to_r(rng):
    curves = {"synthetic / hausdorff": _cmc(rng, 12), "synthetic / mean": _cmc(rng, 12), "bu3dfe / mean": _cmc(rng, 7)}
    fig = viz.plot_cmc(curves)
    ax = fig.axes[0]
    assert len(ax.lines) == 3
    for line, cmc in zip(ax.lines, curves.values()):
        np.testing.assert_array_equal(line.get_xdata(), np.arange(1, len(cmc) + 1))
        np.testing.assert_array_equal(line.get_ydata(), cmc)
    assert [t.get_text() for t in fig.legends[0].get_texts()] == list(curves)
    assert ax.get_xlabel() == "rank" and ax.get_ylabel() == "identification rate"
    assert tuple(map(float, ax.get_ylim())) == (0.0, 1.0)
    ticks = ax.get_xticks()
    assert ticks[0] == 1 and np.all(ticks == np.round(ticks))
    assert _errorbars(ax) == []


def test_cmc_rank1_interval_is_an_error_bar_spanning_lo_to_hi(rng):
    a, b = _cmc(rng), _cmc(rng)
    fig = viz.plot_cmc({"a": {"cmc": a, "rank1_ci": (a[0] - 0.1, a[0] + 0.05)}, "b": b,
                        "c": {"cmc": b, "rank1_ci": (b[0], b[0])}, "d": {"cmc": a}})
    ax = fig.axes[0]
    assert len(ax.lines) == 4  # the error bars add no line
    errorbars = _errorbars(ax)
    assert len(errorbars) == 2
    (x, lo, hi), = _segments(errorbars[0])
    assert (lo, hi) == pytest.approx((a[0] - 0.1, a[0] + 0.05), abs=1e-12)
    (x2, lo2, hi2), = _segments(errorbars[1])
    assert lo2 == pytest.approx(b[0]) and hi2 == pytest.approx(b[0])
    assert abs(x - 1) < 0.5 and abs(x2 - 1) < 0.5 and x != x2  # at rank 1, side by side
    assert [t.get_text() for t in fig.legends[0].get_texts()] == ["a", "b", "c", "d"]


def test_a_single_rank1_interval_is_at_rank_one(rng):
    a = _cmc(rng)
    (x, lo, hi), = _segments(_errorbars(viz.plot_cmc({"a": {"cmc": a, "rank1_ci": (0.1, a[0])}}).axes[0])[0])
    assert x == 1 and (lo, hi) == pytest.approx((0.1, a[0]))


def test_cmc_max_rank_keeps_the_first_ranks(rng):
    fig = viz.plot_cmc({"long": _cmc(rng, 40), "short": _cmc(rng, 5)}, max_rank=10, title="")
    ax = fig.axes[0]
    assert [len(line.get_xdata()) for line in ax.lines] == [10, 5]
    assert ax.get_xlim()[1] < 11 and ax.get_title() == ""


def test_sixteen_curves_differ_in_colour_or_style(rng):
    curves = {f"db{i // 4} / metric{i % 4}": _cmc(rng) for i in range(16)}
    fig = viz.plot_cmc(curves)
    styles = {(line.get_color(), line.get_linestyle()) for line in fig.axes[0].lines}
    assert len(styles) == 16
    assert len({line.get_color() for line in fig.axes[0].lines}) >= 10
    assert len(fig.legends) == 1 and fig.axes[0].get_legend() is None  # the legend is outside the axes
    assert len(fig.legends[0].get_texts()) == 16


# --- ROC ----------------------------------------------------------------------------


def test_roc_is_on_a_log_far_axis_with_the_operating_points_marked():
    far = np.array([0.0, 0.0, 1e-3, 0.02, 0.3, 1.0])
    vr = np.array([0.0, 0.4, 0.6, 0.8, 0.95, 1.0])
    fig = viz.plot_roc({"hausdorff": (far, vr), "mean": (far[2:], vr[2:])}, title="verification")
    ax = fig.axes[0]
    assert ax.get_xscale() == "log"
    assert tuple(map(float, ax.get_xlim())) == pytest.approx((1e-4, 1.0))
    assert ax.get_ylabel() == "verification rate" and ax.get_title() == "verification"
    assert len(ax.lines) == 2 + 2  # the curves, then the two marks
    np.testing.assert_allclose(ax.lines[0].get_xdata(), [1e-4, 1e-4, 1e-3, 0.02, 0.3, 1.0])
    np.testing.assert_array_equal(ax.lines[0].get_ydata(), vr)
    marks = ax.lines[2:]
    assert [float(m.get_xdata()[0]) for m in marks] == [0.001, 0.01]
    assert all(m.get_linestyle() == ":" for m in marks)
    assert [t.get_text() for t in fig.legends[0].get_texts()] == ["hausdorff", "mean"]


def test_roc_axis_reaches_the_smallest_positive_far():
    fig = viz.plot_roc({"a": ([0.0, 3e-6, 0.5, 1.0], [0.1, 0.2, 0.9, 1.0]), "b": ([0.0, 1.0], [0.0, 1.0])})
    ax = fig.axes[0]
    assert ax.get_xlim()[0] == pytest.approx(3e-6)
    assert ax.lines[1].get_xdata()[0] == pytest.approx(3e-6)  # a zero FAR at the axis minimum
    # the axis reaches below 0.01%: that FAR is marked too
    assert [float(m.get_xdata()[0]) for m in ax.lines[2:]] == list(viz.ROC_MARKED_FARS) == [1e-4, 1e-3, 1e-2]


def test_roc_sorts_by_far_and_leaves_the_callers_arrays_alone():
    far, vr = np.array([0.5, 0.0, 1.0, 0.01]), np.array([0.9, 0.2, 1.0, 0.5])
    before = far.copy(), vr.copy()
    line = viz.plot_roc({"a": (far, vr)}).axes[0].lines[0]
    np.testing.assert_allclose(line.get_xdata(), [1e-4, 0.01, 0.5, 1.0])
    np.testing.assert_array_equal(line.get_ydata(), [0.2, 0.5, 0.9, 1.0])
    np.testing.assert_array_equal(far, before[0])
    np.testing.assert_array_equal(vr, before[1])


# --- DET ----------------------------------------------------------------------------


def test_det_draws_both_rates_at_their_normal_deviates():
    fmr = np.array([0.0, 0.0, 1e-3, 0.02, 0.3, 1.0])
    fnmr = np.array([1.0, 0.6, 0.4, 0.2, 0.05, 0.0])
    fig = viz.plot_det({"hausdorff": (fmr, fnmr), "mean": (fmr[2:], fnmr[2:])}, title="verification")
    ax = fig.axes[0]
    assert ax.get_xscale() == ax.get_yscale() == "linear"  # the data are the deviates
    assert ax.get_xlim() == pytest.approx(norm.ppf([1e-4, 0.99])) == ax.get_ylim()
    assert ax.get_title() == "verification" and "false non-match rate" in ax.get_ylabel()
    assert len(ax.lines) == 2 + 2  # the curves, then the marks at 0.1% and 1% (0.01% is the axis' edge)
    # rates of 0 and 1 at the ends of the axis: 0.01% and 99%
    np.testing.assert_allclose(ax.lines[0].get_xdata(), norm.ppf([1e-4, 1e-4, 1e-3, 0.02, 0.3, 0.99]))
    np.testing.assert_allclose(ax.lines[0].get_ydata(), norm.ppf([0.99, 0.6, 0.4, 0.2, 0.05, 1e-4]))
    np.testing.assert_allclose(norm.cdf(ax.lines[1].get_ydata()), [0.4, 0.2, 0.05, 1e-4])
    assert [m.get_xdata()[0] for m in ax.lines[2:]] == pytest.approx(norm.ppf([0.001, 0.01]))
    assert all(m.get_linestyle() == ":" for m in ax.lines[2:])
    labels = ["0.01%", "0.1%", "1%", "5%", "20%", "50%", "80%", "95%", "99%"]
    assert [t.get_text() for t in ax.get_xticklabels()] == labels == [t.get_text() for t in ax.get_yticklabels()]
    np.testing.assert_allclose(ax.get_xticks(), norm.ppf([1e-4, 1e-3, 0.01, 0.05, 0.2, 0.5, 0.8, 0.95, 0.99]))
    assert [t.get_text() for t in fig.legends[0].get_texts()] == ["hausdorff", "mean"]


def test_det_axes_reach_the_smallest_positive_rates():
    fig = viz.plot_det({"a": ([0.0, 3e-6, 0.5, 1.0], [1.0, 0.5, 2e-5, 0.0]), "b": ([0.0, 1.0], [1.0, 0.0])})
    ax = fig.axes[0]
    assert norm.cdf(ax.get_xlim()[0]) == pytest.approx(3e-6) and norm.cdf(ax.get_ylim()[0]) == pytest.approx(2e-5)
    assert norm.cdf(ax.lines[1].get_xdata()[0]) == pytest.approx(3e-6)  # a zero FMR at the axis minimum
    assert [t.get_text() for t in ax.get_xticklabels()][:2] == ["0.001%", "0.01%"]   # 1e-5, 1e-4
    assert [t.get_text() for t in ax.get_yticklabels()][0] == "0.01%"                # 1e-5 is below 2e-5
    assert norm.cdf([m.get_xdata()[0] for m in ax.lines[2:]]) == pytest.approx([1e-4, 1e-3, 1e-2])


def test_det_sorts_by_fmr_and_leaves_the_callers_arrays_alone():
    fmr, fnmr = np.array([0.5, 0.0, 1.0, 0.01, 0.0]), np.array([0.1, 0.5, 0.0, 0.3, 0.9])
    before = fmr.copy(), fnmr.copy()
    line = viz.plot_det({"a": (fmr, fnmr)}).axes[0].lines[0]
    np.testing.assert_allclose(norm.cdf(line.get_xdata()), [1e-4, 1e-4, 0.01, 0.5, 0.99])
    np.testing.assert_allclose(norm.cdf(line.get_ydata()), [0.9, 0.5, 0.3, 0.1, 1e-4])  # at one FMR: FNMR falling
    np.testing.assert_array_equal(fmr, before[0])
    np.testing.assert_array_equal(fnmr, before[1])


def test_det_of_the_measures_is_their_roc():
    from tprl.evaluation import recognition_measures

    rng = np.random.default_rng(0)
    g = np.arange(20)
    p = np.repeat(g, 3)
    D = rng.normal(size=(20, 60)) + 2.0 * (g[:, None] != p[None, :])
    m = recognition_measures(D, g, p, n_resamples=10)
    far, vr = m.roc
    line = viz.plot_det({"a": m.det}).axes[0].lines[0]
    np.testing.assert_allclose(line.get_xdata(), norm.ppf(np.clip(far, 1e-4, 0.99)))
    np.testing.assert_allclose(line.get_ydata(), norm.ppf(np.clip(1 - vr, 1e-4, 0.99)))


# --- rank-1 breakdown --------------------------------------------------------------


def test_breakdown_groups_bars_by_category_in_order_of_first_appearance():
    values = {
        "hausdorff": {"HA": (0.9, 0.8, 0.95), "SU": (0.7, 0.6, 0.8)},
        "mean": {"AN": (0.5, 0.4, 0.6), "SU": (0.75, 0.65, 0.85), "HA": (0.8, 0.7, 0.9)},
        "median": {"HA": (1.0, 0.9, 1.0)},
    }
    fig = viz.plot_rank1_breakdown(values, ylabel="rank-1 rate")
    ax = fig.axes[0]
    assert [t.get_text() for t in ax.get_xticklabels()] == ["HA", "SU", "AN"]
    assert len(ax.patches) == 6
    bars = _bars(ax)
    assert [c.get_label() for c in bars] == list(values)
    assert [len(c) for c in bars] == [2, 3, 1]
    centers = [[round(p.get_x() + p.get_width() / 2) for p in c] for c in bars]
    assert centers == [[0, 1], [0, 1, 2], [0]]  # "mean" in category order; "hausdorff" and "median" leave gaps
    assert [p.get_height() for p in bars[1]] == pytest.approx([0.8, 0.75, 0.5])
    assert [t.get_text() for t in fig.legends[0].get_texts()] == list(values)
    assert ax.get_ylabel() == "rank-1 rate"


def test_breakdown_error_bars_span_the_intervals():
    values = {"a": {"2": (0.6, 0.5, 0.9), "4": (0.3, 0.3, 0.35)}, "b": {"4": (0.0, 0.0, 0.2)}}
    ax = viz.plot_rank1_breakdown(values).axes[0]
    errorbars = _errorbars(ax)
    assert len(errorbars) == 2
    spans = [[(lo, hi) for _, lo, hi in _segments(e)] for e in errorbars]
    np.testing.assert_allclose(spans[0], [(0.5, 0.9), (0.3, 0.35)], atol=1e-12)
    np.testing.assert_allclose(spans[1], [(0.0, 0.2)], atol=1e-12)


def test_breakdown_of_combined_categories_and_many_metrics():
    values = {f"metric {i}": {f"{e}/{k}": (0.7, 0.6, 0.8) for e in EXPRESSIONS for k in "24" if (i, e) != (3, "FE")}
              for i in range(16)}
    ax = viz.plot_rank1_breakdown(values).axes[0]
    assert len(ax.patches) == 16 * 12 - 2
    assert len({(p.get_facecolor(), p.get_hatch()) for c in _bars(ax) for p in c[:1]}) == 16


# --- files, printing ---------------------------------------------------------------


def _all_three(rng):
    a = _cmc(rng)
    return {
        "cmc": viz.plot_cmc({"a": {"cmc": a, "rank1_ci": (a[0] - 0.1, a[0])}, "b": _cmc(rng)}),
        "roc": viz.plot_roc({"a": ([0.0, 1e-3, 0.1, 1.0], [0.3, 0.6, 0.9, 1.0])}),
        "det": viz.plot_det({"a": ([0.0, 1e-3, 0.1, 1.0], [0.7, 0.4, 0.1, 0.0])}),
        "breakdown": viz.plot_rank1_breakdown({"a": {e: (0.8, 0.7, 0.9) for e in EXPRESSIONS},
                                               "b": {"HA": (0.5, 0.4, 0.6)}}),
    }


def test_each_figure_saves_as_a_png_that_is_not_blank(rng, tmp_path, capsys):
    for name, fig in _all_three(rng).items():
        path = tmp_path / f"{name}.png"
        viz.save_figure(fig, path, dpi=DPI)
        assert path.stat().st_size > 0
        with Image.open(path) as image:
            assert image.format == "PNG"
            assert np.asarray(image.convert("L"), dtype=np.float64).std() > 8.0, name
    assert capsys.readouterr() == ("", "")


def test_figures_stay_out_of_pyplot(rng):
    plt = viz._pyplot()
    before = plt.get_fignums()
    _all_three(rng)
    assert plt.get_fignums() == before


# --- bad input ----------------------------------------------------------------------

GOOD = [0.5, 0.8, 1.0]


@pytest.mark.parametrize("curves, match", [
    ({}, "curves is empty"),
    ({"x / y": [[0.5, 0.6]]}, r"curves\['x / y'\].*1-D array, got shape \(1, 2\)"),
    ({"x / y": 0.5}, r"curves\['x / y'\].*got shape \(\)"),
    ({"x / y": []}, r"curves\['x / y'\].*non-empty"),
    ({"ok": GOOD, "bad": [0.5, 1.2]}, r"curves\['bad'\].*\[0, 1\], got values from 0.5 to 1.2"),
    ({"bad": [0.5, np.nan]}, r"curves\['bad'\].*finite"),
    ({"bad": ["a", "b"]}, r"curves\['bad'\].*numbers"),
    ({"bad": {"cmc": GOOD, "rank1_ci": (0.6, 0.7)}}, r"curves\['bad'\]\['rank1_ci'\].*contain the rate 0.5"),
    ({"bad": {"cmc": GOOD, "rank1_ci": (0.3, 0.4)}}, r"curves\['bad'\]\['rank1_ci'\].*contain the rate 0.5"),
    ({"bad": {"cmc": GOOD, "rank1_ci": (0.3,)}}, r"curves\['bad'\]\['rank1_ci'\].*pair \(lo, hi\)"),
    ({"bad": {"cmc": GOOD, "rank1_ci": (-0.1, 0.6)}}, r"curves\['bad'\]\['rank1_ci'\].*\[0, 1\]"),
    ({"bad": {"rates": GOOD}}, r"curves\['bad'\].*keys 'cmc' and optionally 'rank1_ci', got the keys 'rates'"),
])
def test_cmc_bad_input(curves, match):
    with pytest.raises(ValueError, match=match):
        viz.plot_cmc(curves)


def test_cmc_bad_arguments():
    with pytest.raises(TypeError, match="curves must be a dict of label -> CMC curve, got list"):
        viz.plot_cmc([GOOD])
    for max_rank in (0, 2.5, True):
        with pytest.raises(ValueError, match="max_rank must be a positive integer or None"):
            viz.plot_cmc({"a": GOOD}, max_rank=max_rank)


@pytest.mark.parametrize("curves, match", [
    ({}, "curves is empty"),
    ({"bad": [0.0, 0.5, 1.0]}, r"curves\['bad'\] must be a pair \(far, vr\)"),
    ({"bad": ([0.0, 1.0], [0.5])}, r"curves\['bad'\]: far and vr must have the same length, got 2 and 1"),
    ({"bad": ([[0.0, 1.0]], [[0.5, 1.0]])}, r"curves\['bad'\].*far.*1-D"),
    ({"bad": ([0.0, 1.5], [0.5, 1.0])}, r"curves\['bad'\].*false accept rates.*\[0, 1\]"),
    ({"ok": ([0.0, 1.0], [0.5, 1.0]), "bad": ([0.0, 1.0], [-0.5, 1.0])}, r"curves\['bad'\].*verification rates"),
])
def test_roc_bad_input(curves, match):
    with pytest.raises(ValueError, match=match):
        viz.plot_roc(curves)
    with pytest.raises(TypeError, match="curves must be a dict"):
        viz.plot_roc(None)


@pytest.mark.parametrize("curves, match", [
    ({}, "curves is empty"),
    ({"bad": [0.0, 0.5, 1.0]}, r"curves\['bad'\] must be a pair \(fmr, fnmr\)"),
    ({"bad": ([0.0, 1.0], [0.5])}, r"curves\['bad'\]: fmr and fnmr must have the same length, got 2 and 1"),
    ({"bad": ([0.0, 1.5], [0.5, 1.0])}, r"curves\['bad'\].*false match rates.*\[0, 1\]"),
    ({"ok": ([0.0, 1.0], [0.5, 0.0]), "bad": ([0.0, 1.0], [np.nan, 0.0])}, r"curves\['bad'\].*non-match.*finite"),
])
def test_det_bad_input(curves, match):
    with pytest.raises(ValueError, match=match):
        viz.plot_det(curves)
    with pytest.raises(TypeError, match="curves must be a dict"):
        viz.plot_det([(0.0, 1.0)])


@pytest.mark.parametrize("values, match", [
    ({}, "values is empty"),
    ({"hausdorff": {}}, r"values\['hausdorff'\] is empty"),
    ({"hausdorff": [(0.5, 0.4, 0.6)]}, r"values\['hausdorff'\] must be a dict of category"),
    ({"hausdorff": {"HA": (0.5, 0.4)}}, r"values\['hausdorff'\]\['HA'\] must be \(rate, lo, hi\)"),
    ({"hausdorff": {"HA": (1.5, 0.4, 1.6)}}, r"values\['hausdorff'\]\['HA'\].*\[0, 1\]"),
    ({"hausdorff": {"HA": (0.5, 0.6, 0.7)}}, r"values\['hausdorff'\]\['HA'\].*\(0.6, 0.7\) must contain the rate 0.5"),
    ({"hausdorff": {"HA/2": (0.5, 0.4, 0.45)}}, r"values\['hausdorff'\]\['HA/2'\].*must contain the rate 0.5"),
    ({"ok": {"HA": (0.5, 0.4, 0.6)}, "mean": {"SU": (0.5, np.nan, 0.6)}}, r"values\['mean'\]\['SU'\].*finite"),
])
def test_breakdown_bad_input(values, match):
    with pytest.raises(ValueError, match=match):
        viz.plot_rank1_breakdown(values)


def test_breakdown_bad_arguments():
    with pytest.raises(TypeError, match="values must be a dict"):
        viz.plot_rank1_breakdown([("HA", 0.5)])
    with pytest.raises(TypeError, match="ylabel must be a str"):
        viz.plot_rank1_breakdown({"a": {"HA": (0.5, 0.4, 0.6)}}, ylabel=None)


def test_the_new_figures_are_public():
    assert {"plot_cmc", "plot_roc", "plot_det", "plot_rank1_breakdown"} <= set(viz.__all__)
