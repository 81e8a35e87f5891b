"""The race plot: three panels (energy, gap, budget), pit stops marked, written atomically."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from PIL import Image
from synthetic_run import synthetic_tables

from lapmodel.errors import InputError
from racesim.replay.plots import race_figure, race_plot, two_car_gap
from racesim.replay.run_output import laps_from_table


@pytest.fixture
def laps():
    return laps_from_table(synthetic_tables(n_laps=6, cars=("B", "A"), pit_lap=3)[0])


def test_three_panels_with_every_car_and_the_pit_stops(laps) -> None:
    fig = race_figure(laps)
    energy_ax, gap_ax, budget_ax = fig.axes
    assert len(fig.axes) == 3
    assert {line.get_label() for line in energy_ax.get_lines()} >= {"A", "B"}
    assert {line.get_label() for line in budget_ax.get_lines()} >= {"A", "B"}
    # One dotted vertical line per car's pit stop in each panel, at the pit lap.
    for ax in fig.axes:
        pit_lines = [line for line in ax.get_lines() if line.get_linestyle() == ":"]
        assert len(pit_lines) == 2
        assert all(np.allclose(line.get_xdata(), 3) for line in pit_lines)
    # Energy starts full (lap 0) and ends where the log says, in percent.
    a = [line for line in energy_ax.get_lines() if line.get_label() == "A"][0]
    assert a.get_ydata()[0] == pytest.approx(100.0)
    assert a.get_ydata()[-1] == pytest.approx(100 * laps.of("A").energy_end[-1])
    assert gap_ax.get_ylabel() == "t_B - t_A (s)"


def test_gap_is_t_b_minus_t_a_at_each_line(laps) -> None:
    lap, gap = two_car_gap(laps, "A", "B")
    assert lap[0] == 0 and lap[-1] == 6
    assert gap[0] == pytest.approx(-0.5)  # B starts 0.5 s ahead: negative, as in the paper
    # A is 0.1 s a lap slower: B pulls away.
    assert np.all(np.diff(gap) < 0)


def test_more_cars_plot_each_gap_to_the_car_ahead() -> None:
    laps = laps_from_table(synthetic_tables(cars=("B", "A", "C"))[0])
    gap_ax = race_figure(laps).axes[1]
    assert gap_ax.get_ylabel() == "gap to car ahead (s)"
    labels = {line.get_label() for line in gap_ax.get_lines()}
    assert {name for name in labels if not name.startswith("_")} == {"A", "B", "C"}


def test_png_is_written_and_nothing_else(tmp_path: Path) -> None:
    table, _ = synthetic_tables()
    out = race_plot(table, tmp_path / "race.png")
    assert out == tmp_path / "race.png"
    with Image.open(out) as img:
        width, height = img.size
    assert width > 600 and height > 600
    assert [p.name for p in tmp_path.iterdir()] == ["race.png"]


def test_bad_table_is_an_input_error(tmp_path: Path) -> None:
    table, _ = synthetic_tables()
    with pytest.raises(InputError, match="'pitted' missing"):
        race_plot(table.drop(["pitted"]), tmp_path / "race.png")
    assert not (tmp_path / "race.png").exists()


def test_a_race_without_laps_still_gets_its_plot(tmp_path: Path) -> None:
    table, _ = synthetic_tables()
    out = race_plot(table.slice(0, 0), tmp_path / "race.png")
    assert out.is_file()
    assert len(race_figure(laps_from_table(table.slice(0, 0))).axes) == 3
