"""A method has one colour: the UI's run colours and the report's figures read the same palette."""

from evo_ued.common.palette import METHOD_COLOURS, seed_shades
from evo_ued.experiments.report_figures import colours
from evo_ued.tracking.uiview import run_color


def test_ui_and_figures_give_a_method_the_same_colour():
    methods = list(METHOD_COLOURS)
    figure = colours(methods)
    for m in methods:
        assert run_color(METHOD_COLOURS[m], 0) == figure[m] == METHOD_COLOURS[m]
        shades = {run_color(METHOD_COLOURS[m], s) for s in range(3)}
        assert len(shades) == 3 and shades == set(seed_shades(m))   # a shade per seed, all distinct
    assert len(set(figure.values())) == len(methods)
    assert colours(["mine", "yours"]) == {"mine": "#000000", "yours": "#F0E442"}   # spares, in order


def test_editor_study_figure_uses_the_fixed_palette(tmp_path):
    # bench/editor_curves.py's editors.png: each run in its palette colour, not matplotlib's cycle.
    import numpy as np
    from conftest import bench_module
    from PIL import Image

    from evo_ued.common.palette import STUDY_COLOURS, study_colour

    bench = bench_module("editor_curves.py")
    for study in bench.STUDIES.values():
        assert set(study) <= set(STUDY_COLOURS) and len({study_colour(n) for n in study}) == len(study)
    # Two seeds a run; a bin with no value stays a gap, not a zero.
    means = np.array([[0.5, np.nan, 2.25, 3.0], [1.5, np.nan, 0.25, 1.0]])
    curves = {n: {k: means + i for k, _, _ in bench.COLUMNS} for i, n in enumerate(reversed(list(bench.EDITORS)))}
    # The committed CSV is what a later figure is drawn from: it round-trips every value, gaps included.
    bench.write_curves(curves, tmp_path / "curves.csv", seeds={n: [0, 1] for n in curves})
    again = bench.read_curves(tmp_path / "curves.csv")
    assert list(again) == list(curves)
    for n in curves:
        for k in curves[n]:
            np.testing.assert_array_equal(again[n][k], curves[n][k])
    fig = bench.plot(again, tmp_path / "editors.png")
    for ax in fig.axes:
        # A run's mean is its labelled line; its seeds are thin unlabelled lines in the same colour.
        means_drawn = [ln for ln in ax.lines if not ln.get_label().startswith("_")]
        assert {ln.get_label(): ln.get_color() for ln in means_drawn} == {n: STUDY_COLOURS[n] for n in curves}
        assert len(ax.lines) == 3 * len(curves)
        assert ax.get_xlabel() and ax.get_ylabel()
        np.testing.assert_array_equal(means_drawn[0].get_xdata(), [12.5, 37.5, 62.5, 87.5])
        np.testing.assert_allclose(means_drawn[0].get_ydata(), [1.0, np.nan, 1.25, 2.0])  # 'paper': the seeds' mean
    assert "mean of 2 seeds" in fig._suptitle.get_text()
    assert Image.open(tmp_path / "editors.png").info["dpi"][0] >= 299.5 and (tmp_path / "editors.pdf").exists()
