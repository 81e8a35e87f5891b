"""One colour per car, shared by the race plot and the replay so a car looks the same in both."""

from __future__ import annotations

import colorsys

# Saturated hues that neither Rerun's grey-and-blue interface nor the grey track map uses,
# so a car stays recognisable (and a screenshot can find it).
CAR_COLOURS: tuple[tuple[int, int, int], ...] = (
    (230, 40, 40),    # red
    (20, 190, 60),    # green
    (250, 170, 0),    # amber
    (200, 40, 200),   # magenta
    (0, 170, 200),    # cyan
    (140, 90, 30),    # brown
)


def car_colour(index: int) -> tuple[int, int, int]:
    """RGB (0-255) of the car at ``index`` in the log's car order.

    The first cars get the palette above; later ones hues spaced by the golden angle, so a
    20-car field still has 20 different colours.

    >>> car_colour(0), len({car_colour(i) for i in range(20)})
    ((230, 40, 40), 20)
    """
    if index < len(CAR_COLOURS):
        return CAR_COLOURS[index]
    hue = (0.12 + 0.618034 * index) % 1.0
    r, g, b = colorsys.hsv_to_rgb(hue, 0.85, 0.85)
    return (round(255 * r), round(255 * g), round(255 * b))


def car_colour_mpl(index: int) -> tuple[float, float, float]:
    """The same colour as matplotlib wants it (0-1 floats)."""
    r, g, b = car_colour(index)
    return (r / 255.0, g / 255.0, b / 255.0)
