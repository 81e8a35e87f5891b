"""The one settings reader: records, their checks, and the one-line messages it gives."""

from __future__ import annotations

import dataclasses
import tomllib
from dataclasses import dataclass, field
from importlib import resources
from typing import Annotated

import pytest
from racesim_fixtures import scenario_dict, setup_for

from lapmodel.config import Checked, FieldError, at_most, build, parse_toml, positive, read_toml
from lapmodel.errors import InputError
from lapmodel.nash.params import GameParams, SolverSettings, load_game_params
from lapmodel.nash.types import NashOptions


@dataclass(frozen=True)
class _Row(Checked):
    name: str
    size: Annotated[float, positive, at_most(10.0)] = 1.0


@dataclass(frozen=True)
class _Part(Checked):
    count: Annotated[int, positive]
    low: float = 0.0
    high: float = 1.0
    sizes: tuple[float, ...] = ()

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.low > self.high:
            raise FieldError("low", f"must be <= high ({self.high})", self.low)


@dataclass(frozen=True)
class _File(Checked):
    part: _Part
    rows: tuple[_Row, ...] = ()
    extra: _Row | None = None
    note: str = field(default="")


@pytest.mark.parametrize("data, message", [
    ({}, "f.toml: part: missing section"),
    ({"part": {}}, "f.toml: part.count: missing"),
    ({"part": {"count": 1}, "colour": {}}, "f.toml: colour: unknown section, expected one of part, rows, extra, note"),
    ({"part": {"count": 1, "cuont": 2}}, "f.toml: part.cuont: unknown key, expected one of count, low, high, sizes"),
    ({"part": {"count": 1.5}}, "f.toml: part.count: must be an integer, got 1.5"),
    ({"part": {"count": True}}, "f.toml: part.count: must be an integer, got True"),
    ({"part": {"count": 0}}, "f.toml: part.count: must be > 0, got 0"),
    ({"part": {"count": 1, "low": float("inf")}}, "f.toml: part.low: must be finite, got inf"),
    ({"part": {"count": 1, "low": 2.0}}, "f.toml: part.low: must be <= high (1.0), got 2.0"),
    ({"part": {"count": 1, "sizes": [1, "x"]}}, "f.toml: part.sizes: must be a list of numbers, got [1, 'x']"),
    ({"part": 3}, "f.toml: part: must be a table, got 3"),
    ({"part": {"count": 1}, "rows": {"name": "a"}}, "f.toml: rows: must be an array of tables ([[rows]])"),
    ({"part": {"count": 1}, "rows": [{"name": "a"}, {"name": "b", "size": 11.0}]},
     "f.toml: rows[1].size: must be <= 10, got 11.0"),
    ({"part": {"count": 1}, "extra": {"name": "a", "size": -1}}, "f.toml: extra.size: must be > 0, got -1.0"),
])
def test_every_problem_is_one_line_naming_file_field_and_value(data, message):
    with pytest.raises(InputError) as err:
        build(_File, data, "f.toml")
    assert str(err.value).startswith(message) and "\n" not in str(err.value)


def test_a_good_table_becomes_the_typed_record():
    f = build(_File, {"part": {"count": 2, "high": 3, "sizes": [1, 2.5]}, "rows": [{"name": "a"}]}, "f.toml")
    assert f == _File(_Part(2, 0.0, 3.0, (1.0, 2.5)), (_Row("a", 1.0),))
    assert isinstance(f.part.high, float) and isinstance(f.part.sizes, tuple)


def test_checks_run_for_records_made_in_code_too():
    with pytest.raises(InputError, match="count: must be > 0, got -1"):
        _Part(-1)
    with pytest.raises(InputError, match="size: must be <= 10"):
        dataclasses.replace(_Row("a"), size=20.0)


@pytest.mark.parametrize("data", [b"\xff\xfe\x00", bytes(range(256)), b"[part\n"])
def test_a_file_that_is_not_toml_text_is_one_line(data):
    with pytest.raises(InputError, match="^f.toml: not valid TOML"):
        parse_toml(data, "f.toml")


def test_a_missing_file_says_what_it_is(tmp_path):
    with pytest.raises(InputError, match="cannot read scenario"):
        read_toml(tmp_path / "none.toml", "none.toml", "scenario")


def _game_toml_keys() -> dict[str, object]:
    text = (resources.files("lapmodel") / "data" / "game.toml").read_text()
    return {key: value for table in tomllib.loads(text).values() for key, value in table.items()}


def test_every_game_setting_has_one_owner():
    """A key of game.toml has no default in params.py, and a field with a default there is
    not restated in game.toml: each value is written once."""
    keys = _game_toml_keys()
    defaulted = {f.name for f in dataclasses.fields(GameParams) if f.default is not dataclasses.MISSING}
    assert keys, "game.toml states no constants"
    assert not defaulted & set(keys), sorted(defaulted & set(keys))
    required = {f.name for f in dataclasses.fields(GameParams)} - defaulted
    assert required == set(keys)


def test_the_solver_settings_have_one_set_of_defaults():
    game = load_game_params()
    for f in dataclasses.fields(SolverSettings):
        assert getattr(game, f.name) == f.default == getattr(NashOptions(), f.name), f.name
    options = game.nash_options(max_iter=7)
    assert options.max_iter == 7 and options.tol == 1.0 and options.nash_tol_s == game.nash_tol_s


def _game_text(**changes: object) -> str:
    """The shipped game.toml with ``key = value`` lines changed (a new key goes in a table)."""
    lines = (resources.files("lapmodel") / "data" / "game.toml").read_text().splitlines()
    for key, value in changes.items():
        hit = [i for i, line in enumerate(lines) if line.split("=")[0].strip() == key]
        if hit:
            lines[hit[0]] = f"{key} = {value}"
        else:
            lines.insert(lines.index("[best_response]") + 1, f"{key} = {value}")
    return "\n".join(lines) + "\n"


def test_game_toml_may_override_a_solver_setting():
    game = load_game_params(_game_text(max_iter=7))
    assert game.max_iter == 7 and dataclasses.replace(game, max_iter=1000) == load_game_params()


def test_game_toml_problems_name_the_key():
    with pytest.raises(InputError, match="^game.toml: theta: must lie in \\(0, 0.5\\), got 0.7$"):
        load_game_params(_game_text(theta=0.7))
    with pytest.raises(InputError, match="^game.toml: max_rounds: must be an integer, got 2.5$"):
        load_game_params(_game_text(max_rounds=2.5))
    with pytest.raises(InputError, match="^game.toml: position: must be a table"):
        load_game_params("position = 3\n")
    with pytest.raises(InputError, match="^game.toml: w_pos: missing$"):
        load_game_params("[position]\nk_pos = 5.0\n")
    assert load_game_params(_game_text(k_pos=5.0)) == dataclasses.replace(load_game_params(), k_pos=5.0)


def test_the_race_reads_k_pos_and_the_charger_from_their_one_source():
    d = scenario_dict()
    d["chargers"] = {"count": 2, "power_kw": 100.0}
    setup = setup_for(d)
    assert setup.k_pos == load_game_params().k_pos
    curve = setup.info.charge_curve
    assert curve.charger is setup.scenario.chargers and curve.charger.power_kw == 100.0
    assert setup.curves == (curve,) * len(setup.scenario.cars)
    with pytest.raises(InputError, match="constants.k_pos: unknown key"):
        d["constants"] = {"k_pos": 3.0}
        setup_for(d)


def test_the_training_flags_take_their_defaults_from_train_config():
    """train-surrogate's flags restate no default: TrainConfig owns them, and the command's
    help shows its values."""
    from lapmodel.surrogate.train import TrainConfig
    from racesim.cli import all_parsers, build_parser
    from racesim.commands.lapmodel import TrainDefault, train_config

    (parser,) = [p for p in all_parsers(build_parser()) if p.prog.endswith("lapmodel train-surrogate")]
    args = parser.parse_args(["--out", "x"])
    fields = {f.name for f in dataclasses.fields(TrainConfig)}
    flags = {k: v for k, v in vars(args).items() if k in fields}
    assert flags and all(isinstance(v, TrainDefault) for v in flags.values()), flags
    assert train_config(args) == TrainConfig()
    assert "(default: 32,32)" in " ".join(parser.format_help().split())
    given = parser.parse_args(["--out", "x", "--epochs", "7", "--hidden", "8,4", "--seed", "3", "--gp-points", "0"])
    assert train_config(given) == TrainConfig(epochs=7, hidden=(8, 4), seed=3, gp_points=0)
