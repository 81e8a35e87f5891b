"""The bank of chargers in the pit lane: a FIFO queue in front of identical plugs.

The charge curve itself (power taper above the knee) is :class:`lapmodel.charger.ChargeCurve`.
"""

from __future__ import annotations

import heapq

import simpy
import simpy.resources.resource
from simpy.core import BoundClass

from lapmodel.errors import InputError


class ChargerRequest(simpy.resources.resource.Request):
    """A car's request for a charger; once granted, ``charger_id`` names the one it got."""

    charger_id: int = -1


class ChargerBank(simpy.Resource):
    """The pit lane's chargers: a FIFO queue in front of ``count`` identical plugs.

    A ``simpy.Resource`` grants requests in arrival order; this subclass only adds which
    charger a car is plugged into (the lowest free id), so logs can show that no charger
    ever serves two cars at once.

    >>> env = simpy.Environment()
    >>> bank = ChargerBank(env, 2)
    >>> req = bank.request()
    >>> _ = env.run(until=req)
    >>> req.charger_id
    0
    """

    def __init__(self, env: simpy.Environment, count: int) -> None:
        if count < 1:
            raise InputError(f"chargers.count: must be >= 1, got {count!r}")
        super().__init__(env, capacity=count)
        self._free_ids = list(range(count))

    request = BoundClass(ChargerRequest)  # type: ignore[assignment]

    def _do_put(self, event: ChargerRequest) -> None:
        if len(self.users) < self.capacity:
            event.charger_id = heapq.heappop(self._free_ids)
        super()._do_put(event)

    def _do_get(self, event: simpy.resources.resource.Release) -> None:
        request = event.request
        if request in self.users:  # a request that was never granted holds no charger
            heapq.heappush(self._free_ids, request.charger_id)
        super()._do_get(event)
