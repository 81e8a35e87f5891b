"""One interface for running independent jobs: in this process or in a local process pool.

Tournaments (and later advise rollouts) hand an :class:`Executor` a picklable function and
a list of items; results come back in submission order, so a run is deterministic whatever
the number of workers. A Ray backend can be added behind the same two methods.

>>> with make_executor(1) as ex:
...     list(ex.map(abs, [-1, 2, -3]))
[1, 2, 3]
"""

from __future__ import annotations

import concurrent.futures
import multiprocessing
from abc import ABC, abstractmethod
from collections.abc import Callable, Iterable, Iterator
from typing import TypeVar

from lapmodel.errors import InputError

T = TypeVar("T")
R = TypeVar("R")


class Executor(ABC):
    """Runs ``fn`` over items; results in submission order."""

    workers: int = 1

    @abstractmethod
    def map(self, fn: Callable[[T], R], items: Iterable[T]) -> Iterator[R]:
        """Results of ``fn(item)`` for each item, in order, as they become available."""

    def close(self) -> None:  # noqa: B027 (optional hook: in-process has nothing to release)
        """Release workers (no-op in-process)."""

    def __enter__(self) -> Executor:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class InProcessExecutor(Executor):
    """Runs jobs one after the other in this process (no pickling, easiest to debug)."""

    def map(self, fn: Callable[[T], R], items: Iterable[T]) -> Iterator[R]:
        """Lazily apply ``fn`` to each item."""
        return map(fn, items)


class ProcessPoolExecutor(Executor):
    """Runs jobs in ``workers`` local processes (``spawn``: no state leaks from the parent).

    ``fn`` and the items must be picklable (module-level functions, frozen dataclasses).
    """

    def __init__(self, workers: int) -> None:
        self.workers = workers
        self._pool = concurrent.futures.ProcessPoolExecutor(
            max_workers=workers, mp_context=multiprocessing.get_context("spawn"))

    def map(self, fn: Callable[[T], R], items: Iterable[T]) -> Iterator[R]:
        """Submit every item now; yield the results in submission order."""
        return self._pool.map(fn, items)

    def close(self) -> None:
        """Shut the pool down, cancelling jobs not yet started."""
        self._pool.shutdown(wait=True, cancel_futures=True)


def make_executor(workers: int) -> Executor:
    """In-process for one worker, a local process pool for more.

    Raises:
        InputError: ``workers`` is below 1.
    """
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise InputError(f"--workers: must be an integer >= 1, got {workers!r}")
    return InProcessExecutor() if workers == 1 else ProcessPoolExecutor(workers)
