"""The bank of chargers in the pit lane: a FIFO queue in front of identical plugs.

The charge curve itself (power taper above the knee) is :class:`lapmodel.charger.ChargeCurve`.
"""

from __future__ import annotations

import heapq

import simpy
import simpy.resources.resource

from lapmodel.errors import InputError


class ChargerRequest(simpy.resources.resource.Request):
    """A car's request for a charger; once granted, ``charger_id`` names the one it got."""

    charger_id: int = -1

    def __enter__(self) -> ChargerRequest:
        # simpy types the context of any request as its base Put; a bank's is this request.
        return self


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

    def request(self) -> ChargerRequest:
        """Ask for a charger; requests are granted in arrival order."""
        return ChargerRequest(self)

    def _do_put(self, event: simpy.resources.resource.Request) -> None:
        # Only a ChargerRequest carries an id; request() makes nothing else.
        if len(self.users) < self.capacity and isinstance(event, ChargerRequest):
            event.charger_id = heapq.heappop(self._free_ids)
        super()._do_put(event)

    def _do_get(self, event: simpy.resources.resource.Release) -> None:
        request = event.request
        # A request that was never granted holds no charger.
        if isinstance(request, ChargerRequest) and request in self.users:
            heapq.heappush(self._free_ids, request.charger_id)
        super()._do_get(event)
