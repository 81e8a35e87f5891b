"""One colour per car, shared by the race plot and the replay so a car looks the same in both."""

from __future__ import annotations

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
    """RGB (0-255) of the car at ``index`` in the log's car order; the palette repeats.

    >>> car_colour(0), car_colour(len(CAR_COLOURS)) == car_colour(0)
    ((230, 40, 40), True)
    """
    return CAR_COLOURS[index % len(CAR_COLOURS)]


def car_colour_mpl(index: int) -> tuple[float, float, float]:
    """The same colour as matplotlib wants it (0-1 floats)."""
    r, g, b = car_colour(index)
    return (r / 255.0, g / 255.0, b / 255.0)
