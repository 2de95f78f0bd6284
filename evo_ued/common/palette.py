"""One colour per method, defined once: the MLflow UI's run colours and every figure read it.

Okabe-Ito's colour-blind-safe set. In the UI each seed of a method gets a shade of the method's colour
(the colour itself, then lighter and darker), so methods stand apart and seeds of one method stay close.
"""

from __future__ import annotations

METHOD_COLOURS = {
    "ACCEL": "#D55E00",       # vermilion
    "PLR-robust": "#0072B2",  # blue
    "PLR": "#56B4E9",         # sky blue
    "DR": "#009E73",          # bluish green
    "PAIRED": "#CC79A7",      # reddish purple
    "Minimax": "#E69F00",     # orange
}
OTHER = "#777777"

# The editor studies of bench/editor_curves.py (docs/editors.md): all ACCEL, so the run names get their
# own fixed colours from the same set, the default editor/parent choice in ACCEL's vermilion. A name in
# both studies ("original") keeps one colour.
STUDY_COLOURS = {
    "paper": "#D55E00",       # the default editor
    "random_ops": "#0072B2",
    "cell_ops": "#009E73",
    "original": "#E69F00",
    "easy": "#D55E00",        # the default parent choice
    "published": "#CC79A7",
    "batch": "#56B4E9",
    "batch-flip": "#000000",
}


def method_colour(method: str) -> str:
    return METHOD_COLOURS.get(method, OTHER)


def study_colour(name: str) -> str:
    """A study run's fixed colour (``OTHER`` for a name outside ``STUDY_COLOURS``)."""
    return STUDY_COLOURS.get(name, OTHER)


def _mix(colour: str, towards: str, amount: float) -> str:
    a = [int(colour[i:i + 2], 16) for i in (1, 3, 5)]
    b = [int(towards[i:i + 2], 16) for i in (1, 3, 5)]
    return "#" + "".join(f"{round(x + (y - x) * amount):02x}" for x, y in zip(a, b))


def shades_of(colour: str) -> tuple[str, str, str]:
    """``colour``, a lighter and a darker shade of it (black's lighter shades: two greys)."""
    if colour.lower() == "#000000":
        return colour, "#666666", "#999999"
    return colour, _mix(colour, "#ffffff", 0.4), _mix(colour, "#000000", 0.35)


def seed_shades(method: str) -> tuple[str, str, str]:
    """The method's colour, a lighter and a darker shade of it."""
    return shades_of(method_colour(method))
