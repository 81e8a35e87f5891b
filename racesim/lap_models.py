"""The race's lap model, chosen by ``race.lap_model`` in the scenario.

* ``"free"``: the frontier alone (no interaction).
* ``"surrogate"``: the shipped neural surrogate (of :data:`lapmodel.surrogate.model.SHIPPED_METHOD`'s
  laps), on the race's frontier.
* ``"follower"``: the surrogate of the follower's answer to the leader's single-car lap.
* ``"nash"``: every interacting lap solved exactly as the follower surrogate's dataset solved
  its samples (slow, cached on disk under :func:`lapmodel.frontier.cache_dir`), budgets for
  gap targets from that surrogate.
* ``"stackelberg"``: every interacting lap solved exactly as the leader-follower lap (the car
  ahead commits, the car behind answers; minutes a lap, cached on disk the same way), budgets
  for gap targets from the shipped surrogate's inversion.

The surrogate is refused, with the reason, when the race's car or track is not the one it
was trained for, or when the physics it was trained with has changed since.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from lapmodel.errors import ArtifactError, InputError
from lapmodel.frontier import Frontier, cache_dir
from lapmodel.track.lookup import track_id
from lapmodel.transition import FreeAirLapModel, LapModel, NashLapModel, SurrogateLapModel
from racesim.scenario import Scenario

if TYPE_CHECKING:
    from lapmodel.surrogate.model import Surrogate


EXACT_METHOD = {"nash": "follower", "stackelberg": "stackelberg"}
"""The dataset method whose solve answers each interacting lap of an exact lap model."""
SURROGATE_OF = {"surrogate": None, "follower": "follower", "nash": "follower", "stackelberg": None}
"""The shipped surrogate a lap model races or takes its budgets from, by method (None: the
one ``lap_model = "surrogate"`` races)."""


def load_checked_surrogate(scenario: Scenario, method: str | None = None) -> Surrogate:
    """A shipped surrogate (``method``'s, or the one ``"surrogate"`` races), after checking
    it fits the scenario's track, car and physics.

    Raises:
        InputError: the scenario's vehicle or track is not the surrogate's (naming both).
        ArtifactError: the weights are missing or unreadable, or the physics changed.
    """
    from lapmodel.surrogate.dataset import dataset_physics_hash
    from lapmodel.surrogate.model import SHIPPED_METHOD, load_surrogate

    race = scenario.race
    s = load_surrogate(method=method or SHIPPED_METHOD)
    meta = s.meta
    for i, car in enumerate(scenario.cars):
        if car.vehicle not in (None, meta.get("vehicle")):
            raise InputError(f"{scenario.source}: cars[{i}].vehicle: the surrogate was trained for "
                             f"{meta.get('vehicle')!r} only, got {car.vehicle!r}; use lap_model = \"free\"")
    if race.vehicle != meta.get("vehicle"):
        raise InputError(f"{scenario.source}: race.vehicle: the surrogate was trained for {meta.get('vehicle')!r}, "
                         f"got {race.vehicle!r}; use lap_model = \"free\"")
    if track_id(race.track) != track_id(str(meta.get("track"))):
        raise InputError(f"{scenario.source}: race.track: the surrogate was trained on {meta.get('track')!r}, "
                         f"got {race.track!r}; use lap_model = \"free\"")
    want = dataset_physics_hash(race.track, race.vehicle, float(meta["ds"]), str(meta.get("method", "ibr")))
    if meta.get("dataset_physics_hash") != want:
        raise ArtifactError(f"lapmodel/data/surrogate: physics_hash: the surrogate was trained with other physics "
                            f"({str(meta.get('dataset_physics_hash'))[:12]} vs {want[:12]}); rebuild the dataset "
                            f"and retrain (docs/surrogate.md)")
    return s


def refuse_missing_surrogate(scenario: Scenario) -> None:
    """Refuse, before anything is solved, a lap model that needs a surrogate of a circuit
    that has none ("surrogate", and "nash", which takes its budgets from it).

    Raises:
        InputError: one line naming the circuit, the surrogates that exist and the commands
            that build one.
    """
    race = scenario.race
    if race.lap_model == "free":
        return
    from lapmodel.surrogate.model import SHIPPED_METHOD, load_surrogate

    method = SURROGATE_OF[race.lap_model] or SHIPPED_METHOD
    trained_on = track_id(str(load_surrogate(method=method).meta.get("track")))  # a name, or a path for a dataset built from one
    circuit = track_id(race.track)
    if circuit != trained_on:
        raise InputError(f"{scenario.source}: race.lap_model: {race.lap_model!r} needs a surrogate of "
                         f"{circuit!r}; surrogates exist for: {trained_on}; build one with "
                         f"`racesim lapmodel build-dataset --track {race.track} --method follower --samples N --out FILE` and "
                         "`racesim lapmodel train-surrogate` (docs/surrogate.md), or use lap_model = \"free\"")


def make_lap_model(scenario: Scenario, frontier: Frontier, *, nash_fallback: bool = False) -> LapModel:
    """The lap model the scenario asks for.

    Args:
        scenario: the validated scenario.
        frontier: the race's free-air frontier.
        nash_fallback: with "nash" or "stackelberg", a lap whose game does not solve takes
            the surrogate's lap (flagged as clamped) instead of stopping the race.
    """
    kind = scenario.race.lap_model
    if kind == "free":
        return FreeAirLapModel(frontier)
    s = load_checked_surrogate(scenario, SURROGATE_OF[kind])
    surrogate = SurrogateLapModel(frontier, s)
    if kind not in EXACT_METHOD:
        return surrogate
    from lapmodel.surrogate.dataset import NashSolve, dataset_physics_hash

    race, ds, method = scenario.race, float(s.meta["ds"]), EXACT_METHOD[kind]
    h = dataset_physics_hash(race.track, race.vehicle, ds, method)
    solve = NashSolve(race.track, race.vehicle, ds, method)
    return NashLapModel(frontier, solve, cache_dir() / f"nash_laps_{h[:16]}", gap_min=float(s.x_lo[0]),
                        gap_max=float(s.x_hi[0]), inverse=surrogate,
                        fallback=surrogate if nash_fallback else None, physics_hash=h)
