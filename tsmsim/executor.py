"""One executor for every parallel job: local worker processes, or a Dask cluster.

``tsmsim batch`` (simulation sweeps), ``tsmsim estimate --every`` (flow over a
recording) and ``tsmsim report`` hand independent tasks to :func:`run_tasks`.
It runs them

- in this process when ``workers == 1`` and no scheduler is given (no start-up
  cost, easiest to debug);
- on ``workers`` local processes (:class:`concurrent.futures.ProcessPoolExecutor`
  with the ``spawn`` start method: numba's threading layers are not safe to fork);
- on a running Dask distributed cluster when ``scheduler`` is its address
  (``tcp://host:8786``); tsmsim must be installed on its workers. Dask is
  imported only then (``pip install 'tsmsim[dask]'``).

Tasks are submitted a few at a time (at most ``2 * workers`` in flight), so a
sweep of many thousands of tasks holds only their results in memory, and a
result can be consumed (written to disk) as soon as it arrives.

Every task must be a picklable top-level function applied to picklable
arguments, and must be deterministic in them: the result does not depend on
the executor, the number of workers or the order of completion.
"""

from __future__ import annotations

import multiprocessing
import os
from collections import deque
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from typing import Any, TypeVar

__all__ = ["default_workers", "run_tasks"]

T = TypeVar("T")
R = TypeVar("R")

_IN_FLIGHT_PER_WORKER = 2
"""Tasks submitted ahead per worker: enough to keep workers busy, few enough to bound memory."""


def default_workers() -> int:
    """Worker processes used when none is asked for: the CPUs this process may run on."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


def _check_workers(workers: int | None) -> int:
    if workers is None:
        return default_workers()
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ValueError(f"workers must be an integer >= 1, got {workers!r}")
    return workers


def run_tasks(function: Callable[[T], R], items: Iterable[T], *, workers: int | None = 1,
              scheduler: str | None = None, ordered: bool = True) -> Iterator[tuple[int, R]]:
    """Apply ``function`` to each item in parallel; yield ``(index, result)`` pairs.

    Parameters
    ----------
    function : callable
        A picklable top-level function of one argument.
    items : iterable
        The arguments; consumed lazily, a few ahead of the results.
    workers : int or None
        Local worker processes (``None``: one per CPU); ignored with
        ``scheduler``. ``1`` runs every task in this process.
    scheduler : str or None
        Address of a Dask distributed scheduler to run the tasks on instead.
    ordered : bool
        Yield in the order of ``items`` (results that finish early wait), or
        as the tasks finish.

    Yields
    ------
    (int, result)
        The item's position in ``items`` and ``function(item)``. An exception
        raised by a task is raised here, at its turn, after the tasks in
        flight are cancelled.
    """
    if scheduler is not None:
        yield from _run_dask(function, items, scheduler, ordered)
        return
    workers = _check_workers(workers)
    if workers == 1:
        for index, item in enumerate(items):
            yield index, function(item)
        return
    context = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(max_workers=workers, mp_context=context) as pool:
        yield from _drain(lambda item: pool.submit(function, item), items, workers, ordered,
                          _wait_local, lambda f: f.result(), lambda f: f.cancel())


def _wait_local(futures: list[Future]) -> set[Future]:
    done, _ = wait(futures, return_when=FIRST_COMPLETED)
    return done


def _drain(submit: Callable[[Any], Any], items: Iterable, workers: int, ordered: bool,
           wait_some: Callable[[list], set], result_of: Callable[[Any], Any],
           cancel: Callable[[Any], Any]) -> Iterator[tuple[int, Any]]:
    """Keep ``_IN_FLIGHT_PER_WORKER * workers`` tasks submitted; yield results as asked."""
    limit = _IN_FLIGHT_PER_WORKER * workers
    source = iter(enumerate(items))
    in_flight: dict[Any, int] = {}
    finished: dict[int, Any] = {}  # ordered mode: results waiting for an earlier one
    queue: deque[int] = deque()  # ordered mode: indices in submission order
    exhausted = False
    try:
        while True:
            while not exhausted and len(in_flight) + len(finished) < limit:
                try:
                    index, item = next(source)
                except StopIteration:
                    exhausted = True
                    break
                in_flight[submit(item)] = index
                queue.append(index)
            if not in_flight and not finished:
                return
            if in_flight:
                for future in wait_some(list(in_flight)):
                    finished[in_flight.pop(future)] = future
            if ordered:
                while queue and queue[0] in finished:
                    index = queue.popleft()
                    yield index, result_of(finished.pop(index))
            else:
                for index in sorted(finished):
                    yield index, result_of(finished.pop(index))
    finally:
        for future in in_flight:
            cancel(future)


def _run_dask(function: Callable, items: Iterable, scheduler: str, ordered: bool) -> Iterator[tuple[int, Any]]:
    try:
        from distributed import Client, as_completed
    except ImportError as err:  # pragma: no cover - depends on the install
        raise ValueError(
            f"--scheduler {scheduler!r} needs Dask distributed: pip install 'tsmsim[dask]' ({err})") from err
    try:
        client = Client(scheduler, timeout="10s", set_as_default=False)
    except OSError as err:
        raise ValueError(f"cannot reach the Dask scheduler at {scheduler!r}: {err}") from err
    done = as_completed(loop=client.loop)  # not set as the default client: name its loop

    def submit(item: Any) -> Any:
        future = client.submit(function, item, pure=False)
        done.add(future)
        return future

    try:
        workers = max(1, sum(client.nthreads().values()))
        yield from _drain(submit, items, workers, ordered, lambda _: {next(done)},
                          lambda f: f.result(), lambda f: f.cancel())
    finally:
        client.close()
