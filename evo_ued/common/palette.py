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


def method_colour(method: str) -> str:
    return METHOD_COLOURS.get(method, OTHER)


def _mix(colour: str, towards: str, amount: float) -> str:
    a = [int(colour[i:i + 2], 16) for i in (1, 3, 5)]
    b = [int(towards[i:i + 2], 16) for i in (1, 3, 5)]
    return "#" + "".join(f"{round(x + (y - x) * amount):02x}" for x, y in zip(a, b))


def seed_shades(method: str) -> tuple[str, str, str]:
    """The method's colour, a lighter and a darker shade of it."""
    c = method_colour(method)
    return c, _mix(c, "#ffffff", 0.4), _mix(c, "#000000", 0.35)
