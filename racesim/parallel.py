"""One interface for running independent jobs: in this process, a local process pool, or Ray.

Tournaments, advise rollouts and dataset builds hand an :class:`Executor` a picklable
function and a list of items; ``map`` gives the results in submission order, so a run is
deterministic whatever the number of workers or the backend (``as_completed`` gives them as
they finish, for results that carry their own keys: a dataset's rows). Ray is an optional extra
(``pip install -e '.[ray]'``): :class:`RayExecutor` starts a lean local instance (no
dashboard, workers' logs not forwarded) or joins a cluster at ``address``.

>>> with make_executor(1) as ex:
...     list(ex.map(abs, [-1, 2, -3]))
[1, 2, 3]
"""

from __future__ import annotations

import concurrent.futures
import contextlib
import multiprocessing
import os
import signal
import sys
import threading
from abc import ABC, abstractmethod
from collections.abc import Callable, Iterable, Iterator
from typing import Any, TypeVar

from lapmodel.errors import InputError

T = TypeVar("T")
R = TypeVar("R")


class Executor(ABC):
    """Runs ``fn`` over items; results in submission order."""

    workers: int = 1

    @abstractmethod
    def map(self, fn: Callable[[T], R], items: Iterable[T]) -> Iterator[R]:
        """Results of ``fn(item)`` for each item, in order, as they become available."""

    def as_completed(self, fn: Callable[[T], R], items: Iterable[T]) -> Iterator[R]:
        """Results of ``fn(item)`` as each finishes (in-process: in order). For jobs whose
        results carry their own keys (a dataset's rows): a long job does not hold back the
        ones behind it."""
        return self.map(fn, items)

    def close(self) -> None:  # noqa: B027 (optional hook: in-process has nothing to release)
        """Release workers (no-op in-process)."""

    def __enter__(self) -> Executor:
        return self

    def __exit__(self, *exc: object) -> None:
        if exc[0] is not None and issubclass(exc[0], KeyboardInterrupt):  # type: ignore[arg-type]
            self.abort()
        else:
            self.close()

    def abort(self) -> None:
        """Stop at once after an interrupt: running jobs are abandoned (default: :meth:`close`)."""
        self.close()


class InProcessExecutor(Executor):
    """Runs jobs one after the other in this process (no pickling, easiest to debug)."""

    def map(self, fn: Callable[[T], R], items: Iterable[T]) -> Iterator[R]:
        """Lazily apply ``fn`` to each item."""
        return map(fn, items)


class ProcessPoolExecutor(Executor):
    """Runs jobs in ``workers`` local processes.

    By default the workers are fresh interpreters (``spawn``: no state leaks from the
    parent), each importing the code and preparing what it needs, a second or more.
    With ``inherit`` they are copies of this process (``fork``, where the platform has it):
    its imports and caches (a prepared race) come with them, so they start in
    milliseconds. A copy made while another thread runs may inherit a lock that thread
    held, so a process already running a second thread gets fresh interpreters instead;
    :meth:`start` makes the copies at once, before this process starts a thread of its own
    (a progress bar).

    ``fn`` and the items must be picklable (module-level functions, frozen dataclasses).
    Workers ignore Ctrl-C (the terminal sends it to the whole process group) and end on
    SIGTERM: the parent decides, and after an interrupt it ends them (:meth:`abort`) instead
    of waiting.
    """

    def __init__(self, workers: int, *, inherit: bool = False) -> None:
        self.workers = workers
        method = "fork" if inherit and can_copy_this_process() else "spawn"
        self._pool = concurrent.futures.ProcessPoolExecutor(
            max_workers=workers, mp_context=multiprocessing.get_context(method),
            initializer=_ignore_interrupts)

    def start(self) -> None:
        """Make the worker processes now (and wait until each has run a job)."""
        list(self._pool.map(_nothing, range(self.workers)))

    def map(self, fn: Callable[[T], R], items: Iterable[T]) -> Iterator[R]:
        """Submit every item now; yield the results in submission order."""
        return self._pool.map(fn, items)

    def as_completed(self, fn: Callable[[T], R], items: Iterable[T]) -> Iterator[R]:
        """Submit every item now; yield each result as its job finishes."""
        futures = [self._pool.submit(fn, item) for item in items]
        return (f.result() for f in concurrent.futures.as_completed(futures))

    def close(self) -> None:
        """Shut the pool down, cancelling jobs not yet started."""
        self._pool.shutdown(wait=True, cancel_futures=True)

    def abort(self) -> None:
        """Cancel pending jobs and terminate the workers (a solve may run for minutes)."""
        # concurrent.futures has no public way to stop a running job: end its process
        processes = list((getattr(self._pool, "_processes", None) or {}).values())
        self._pool.shutdown(wait=False, cancel_futures=True)
        for proc in processes:
            proc.terminate()
        # The pool's own thread reaps the workers too, so Process.is_alive may never learn
        # that a worker it lost the race for has gone: ask the system about the pid instead.
        for proc in processes:
            proc.join(timeout=5)
            if proc.pid is not None and _running(proc.pid):  # still starting up, or it caught SIGTERM
                proc.kill()
                proc.join(timeout=5)


def can_copy_this_process() -> bool:
    """Whether a worker can start as a copy of this process (``fork``): the platform has it
    and no other thread runs yet (a copy may inherit a lock another thread held)."""
    return "fork" in multiprocessing.get_all_start_methods() and threading.active_count() == 1


def _running(pid: int) -> bool:
    """Whether this process's child ``pid`` exists and has not yet exited (a zombie has)."""
    try:
        os.kill(pid, 0)
    except (ProcessLookupError, PermissionError):  # gone, or the pid now belongs to another user
        return False
    try:
        with open(f"/proc/{pid}/stat") as f:
            state, ppid = f.read().rpartition(")")[2].split()[:2]
    except (FileNotFoundError, ValueError):
        return not os.path.isdir("/proc/self")  # no procfs: trust os.kill
    # a pid taken over by a process that is not our child: ours has gone
    return state not in ("Z", "X") and int(ppid) == os.getpid()


class RayExecutor(Executor):
    """Runs jobs as Ray tasks, ``workers`` at a time; results in submission order.

    Joins the running Ray instance if there is one; else connects to ``address`` or starts
    a local instance with ``workers`` CPUs, without the dashboard and without forwarding
    the workers' logs. It shuts down on close only the instance it started.

    Raises:
        InputError: Ray is not installed, or ``address`` cannot be reached.
    """

    def __init__(self, workers: int, address: str | None = None) -> None:
        try:
            import ray
        except ModuleNotFoundError:
            raise InputError("--ray: Ray is not installed; pip install -e '.[ray]'") from None
        self.workers = workers
        self._ray = ray
        self._started = False
        if not ray.is_initialized():
            try:
                if address:
                    ray.init(address=address, log_to_driver=False)
                else:
                    # workers import job functions by module, like a spawned process pool:
                    # give them this process's import path
                    env = {"env_vars": {"PYTHONPATH": os.pathsep.join(p for p in sys.path if p)}}
                    ray.init(num_cpus=workers, include_dashboard=False, log_to_driver=False,
                             runtime_env=env)
            except ConnectionError as exc:
                raise InputError(f"--ray-address: cannot connect to {address!r} ({exc})") from None
            self._started = True

    def map(self, fn: Callable[[T], R], items: Iterable[T]) -> Iterator[R]:
        """Submit every item now; yield the results in submission order."""
        remote: Any = self._ray.remote(num_cpus=1)(_call)
        fn_ref = self._ray.put(fn)
        refs = [remote.remote(fn_ref, item) for item in items]
        return (self._ray.get(ref) for ref in refs)

    def as_completed(self, fn: Callable[[T], R], items: Iterable[T]) -> Iterator[R]:
        """Submit every item now; yield each result as its task finishes."""
        remote: Any = self._ray.remote(num_cpus=1)(_call)
        fn_ref = self._ray.put(fn)
        pending = [remote.remote(fn_ref, item) for item in items]

        def finished() -> Iterator[R]:
            nonlocal pending
            while pending:
                done, pending = self._ray.wait(pending, num_returns=1)
                yield self._ray.get(done[0])

        return finished()

    def close(self) -> None:
        """Shut down the Ray instance if this executor started it."""
        if self._started and self._ray.is_initialized():
            self._ray.shutdown()
        self._started = False


SWITCH_INTERVAL_S = 5e-4
"""The GIL's switch interval while this process computes beside a pool (Python's default: 5 ms)."""


@contextlib.contextmanager
def sharing_the_gil() -> Iterator[None]:
    """Let the pool's threads in while this process computes a share of the jobs itself.

    A job goes to its worker through a pipe, written by a thread of this process in chunks
    of the pipe's size; after each chunk that thread waits for the GIL, which a computing
    thread hands over only every switch interval. With Python's 5 ms, the 3.6 MB of a prepared
    race could reach its worker only after this process had finished its own share
    (docs/advise.md, Speed). The interval is shortened only for the block and restored after;
    nothing else in the process depends on it.
    """
    before = sys.getswitchinterval()
    sys.setswitchinterval(min(before, SWITCH_INTERVAL_S))
    try:
        yield
    finally:
        sys.setswitchinterval(before)


def _call(fn: Callable[[T], R], item: T) -> R:
    return fn(item)


def _ignore_interrupts() -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    # A copy of this process inherits its SIGTERM handler, which raises KeyboardInterrupt:
    # terminated between jobs, the copy would print that as a traceback. A worker made
    # afresh ends quietly on SIGTERM, so a copy does too.
    signal.signal(signal.SIGTERM, signal.SIG_DFL)


def _nothing(i: int) -> int:
    return i


def make_executor(workers: int, *, ray: bool = False, ray_address: str | None = None,
                  inherit: bool = False) -> Executor:
    """In-process for one worker, a local process pool for more, or Ray when asked.

    Args:
        workers: parallel jobs (Ray: CPUs of a local instance).
        ray: run on Ray (``--ray``).
        ray_address: a running Ray cluster to join (``--ray-address``; implies ``ray``).
        inherit: local workers start as copies of this process (:class:`ProcessPoolExecutor`).

    Raises:
        InputError: ``workers`` is below 1, or Ray is asked for but unavailable.
    """
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise InputError(f"--workers: must be an integer >= 1, got {workers!r}")
    if ray or ray_address:
        return RayExecutor(workers, ray_address)
    return InProcessExecutor() if workers == 1 else ProcessPoolExecutor(workers, inherit=inherit)
