"""A method has one colour: the UI's run colours and the report's figures read the same palette."""

from evo_ued.common.palette import METHOD_COLOURS, seed_shades
from evo_ued.experiments.report_figures import colours
from evo_ued.tracking.uiview import run_color


def test_ui_and_figures_give_a_method_the_same_colour():
    methods = list(METHOD_COLOURS)
    figure = colours(methods)
    for m in methods:
        assert run_color(m, 0) == figure[m] == METHOD_COLOURS[m]
        shades = {run_color(m, s) for s in range(3)}
        assert len(shades) == 3 and shades == set(seed_shades(m))   # a shade per seed, all distinct
    assert len(set(figure.values())) == len(methods)
    assert colours(["mine", "yours"]) == {"mine": "#000000", "yours": "#F0E442"}   # spares, in order


def test_editor_study_figure_uses_the_fixed_palette(tmp_path):
    # bench/editor_curves.py's editors.png: each run in its palette colour, not matplotlib's cycle.
    import importlib.util
    from pathlib import Path

    import numpy as np
    from PIL import Image

    from evo_ued.common.palette import STUDY_COLOURS, study_colour

    path = Path(__file__).resolve().parents[1] / "bench" / "editor_curves.py"
    spec = importlib.util.spec_from_file_location("editor_curves", path)
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    for study in bench.STUDIES.values():
        assert set(study) <= set(STUDY_COLOURS) and len({study_colour(n) for n in study}) == len(study)
    steps = np.arange(0, 100, 5.0)
    curves = {n: {k: (steps, steps / 10) for k, _, _ in bench.COLUMNS} for n in reversed(list(bench.EDITORS))}
    fig = bench.plot(curves, np.array([0.0, 100.0]), tmp_path / "editors.png")
    for ax in fig.axes:
        assert {ln.get_label(): ln.get_color() for ln in ax.lines} == {n: STUDY_COLOURS[n] for n in curves}
        assert ax.get_xlabel() and ax.get_ylabel()
    assert Image.open(tmp_path / "editors.png").info["dpi"][0] >= 299.5 and (tmp_path / "editors.pdf").exists()
