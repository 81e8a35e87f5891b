"""The one exception family of racesim.

Every package (lapmodel, racesim, strategies) raises these, so the command line can turn
them into one clear line and an exit status instead of a traceback.
"""

from __future__ import annotations


class RacesimError(Exception):
    """Base class of every error racesim raises on purpose."""


class InputError(RacesimError, ValueError):
    """Bad user input: a file, a field or a value that cannot be used (exit status 2).

    The message names the file and field and shows the value it got, e.g.
    ``scenarios/x.toml: race.laps: must be > 0, got -3``.
    """


class SolveError(RacesimError):
    """A numerical solve that did not converge; never passed on as a result (exit status 1).

    Attributes:
        status: the solver's return status (e.g. IPOPT's ``return_status``).
        iterations: iterations used before it stopped.
    """

    def __init__(self, message: str, status: str = "unknown", iterations: int = -1) -> None:
        super().__init__(message)
        self.status = status
        self.iterations = iterations


class ArtifactError(InputError):
    """A shipped or cached artifact (frontier, dataset, weights, policy) that cannot be used:
    missing, of the wrong schema, or made with other physics (its hash differs)."""
