"""The race plot (race.png), in the style of the paper's figure 6.

Three panels over lap number: battery energy of each car (%), the time gap (``t_B - t_A``
for two cars, as in the paper; each car's gap to the car ahead for more), and the energy
budget each car drove per lap (%). Pit stops are marked in every panel in the car's colour.
Drawn with matplotlib's object API on an Agg canvas: no display and no global backend state.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import pyarrow as pa
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from lapmodel.files import write_via
from racesim.replay.colours import car_colour_mpl
from racesim.replay.run_output import Laps, laps_from_table

if TYPE_CHECKING:
    from racesim.log import RaceLog
    from racesim.scenario import Scenario

RACE_PNG = "race.png"
_SIZE_IN = (8.0, 7.5)
# Cars may drive identical races (same strategy); dashes keep the later ones visible on top.
_LINE_STYLES = ("-", "--", "-.")
_DPI = 110


def race_plot(laps_table: pa.Table | Laps, out_png: str | Path, title: str | None = None) -> Path:
    """Draw the race plot of a lap table and write it to ``out_png`` (atomically).

    Args:
        laps_table: laps.parquet as a table (or already as :class:`Laps`).
        out_png: where to write the PNG.
        title: figure title; by default the cars and the number of laps.

    Returns:
        The path written.
    """
    laps = laps_table if isinstance(laps_table, Laps) else laps_from_table(laps_table)
    fig = race_figure(laps, title)
    return write_via(out_png, lambda tmp: FigureCanvasAgg(fig).print_png(tmp))


def write_race_plot(log: RaceLog, scenario: Scenario, out_dir: str | Path) -> Path:
    """The ``racesim run`` post-run writer: ``out_dir/race.png`` from the race's log."""
    summary = log.summary()
    winner = summary.get("winner") or "none"
    title = (f"{scenario.race.track}, {scenario.race.laps} laps: winner {winner} "
             f"(dotted: pit stops)")
    return race_plot(log.lap_table(), Path(out_dir) / RACE_PNG, title=title)


def race_figure(laps: Laps, title: str | None = None) -> Figure:
    """The three-panel figure (energy, gap, budget over laps) of a race's laps."""
    fig = Figure(figsize=_SIZE_IN, dpi=_DPI, layout="constrained")
    energy_ax, gap_ax, budget_ax = fig.subplots(3, 1, sharex=True)
    for i, car in enumerate(laps.cars):
        _draw_car(energy_ax, budget_ax, laps.of(car), i)
        _mark_pit_stops((energy_ax, gap_ax, budget_ax), laps.of(car), i)
    if laps.cars:
        _draw_gaps(gap_ax, laps)
        energy_ax.legend(loc="upper right", fontsize=8, ncols=min(len(laps.cars), 4))
    else:
        energy_ax.text(0.5, 0.5, "no car completed a lap", ha="center", va="center",
                       transform=energy_ax.transAxes)
    energy_ax.set_ylabel("battery energy (%)")
    budget_ax.set_ylabel("energy per lap (%)")
    budget_ax.set_xlabel("lap")
    for ax in (energy_ax, gap_ax, budget_ax):
        ax.grid(True, alpha=0.3)
    n_laps = int(laps.lap.max()) if laps.lap.size else 0
    fig.suptitle(title or f"{' vs '.join(laps.cars)}, {n_laps} laps (dotted: pit stops)",
                 fontsize=10)
    return fig


def _draw_car(energy_ax: Axes, budget_ax: Axes, mine: Laps, index: int) -> None:
    """One car's battery energy (from the start line on) and its budget per lap, in %."""
    colour = car_colour_mpl(index)
    style = _LINE_STYLES[index % len(_LINE_STYLES)]
    car = mine.cars[0]
    lap_axis = np.concatenate([[mine.lap[0] - 1], mine.lap])
    energy = 100 * np.concatenate([[mine.energy_start[0]], mine.energy_end])
    energy_ax.plot(lap_axis, energy, color=colour, ls=style, label=car, lw=1.6)
    budget_ax.step(mine.lap, 100 * mine.budget, where="mid", color=colour, ls=style,
                   label=car, lw=1.4)


def _mark_pit_stops(axes: tuple[Axes, ...], mine: Laps, index: int) -> None:
    """A dotted line at each pit lap in every panel; the energy charged in the first."""
    colour = car_colour_mpl(index)
    for lap, charged in zip(mine.lap[mine.pitted], mine.energy_charged[mine.pitted],
                            strict=True):
        for ax in axes:
            ax.axvline(lap, color=colour, ls=":", lw=1.0)
        axes[0].annotate(f"pit {mine.cars[0]}: +{100 * charged:.1f} %",
                         (lap, 0.04 + 0.09 * index), xycoords=("data", "axes fraction"),
                         xytext=(3, 0), textcoords="offset points", fontsize=7, color=colour)


def _draw_gaps(ax: Axes, laps: Laps) -> None:
    """``t_B - t_A`` at each line for two cars; each car's gap to the car ahead for more."""
    if len(laps.cars) == 2:
        a, b = sorted(laps.cars)
        lap_axis, gap = two_car_gap(laps, a, b)
        ax.plot(lap_axis, gap, color="0.2", lw=1.6)
        ax.axhline(0.0, color="0.5", lw=0.8)
        ax.set_ylabel(f"t_{b} - t_{a} (s)")
        return
    for i, car in enumerate(laps.cars):
        mine = laps.of(car)
        ax.plot(mine.lap, mine.gap_ahead, color=car_colour_mpl(i), lw=1.2, label=car,
                ls=_LINE_STYLES[i % len(_LINE_STYLES)])
    ax.set_ylabel("gap to car ahead (s)")
    ax.legend(loc="upper right", fontsize=8, ncols=min(len(laps.cars), 4))


def two_car_gap(laps: Laps, a: str, b: str) -> tuple[np.ndarray, np.ndarray]:
    """Lap numbers (0 = the start line) and ``t_b - t_a`` at that line (s), where both got there.

    Negative means ``b`` is ahead, as in the paper's eq. 6-7.
    """
    la, lb = laps.of(a), laps.of(b)
    cross_a = dict(zip(la.lap.tolist(), la.t_end, strict=True))
    cross_b = dict(zip(lb.lap.tolist(), lb.t_end, strict=True))
    cross_a[int(la.lap[0]) - 1] = la.t_start[0]
    cross_b[int(lb.lap[0]) - 1] = lb.t_start[0]
    common = sorted(set(cross_a) & set(cross_b))
    return np.array(common), np.array([cross_b[k] - cross_a[k] for k in common])
