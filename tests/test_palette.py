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
