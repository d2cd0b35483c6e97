"""Independent units of work over the local cores or a Dask cluster, gathered in a fixed order.

A *unit* is one call ``fn(item)`` that depends on its item alone (a log's evaluation, a chunk of
Monte Carlo runs, a sweep point): whatever runs it — this process (``--jobs 1``), a pool of local
processes (``--jobs N``, by default every core the process may use) or a Dask cluster (``--dask
ADDRESS``) — its result is the same, and :func:`run_units` returns the results in the order of the
items, not of completion, so that what is built from them is bit for bit the same whatever the number
of workers (docs/cluster.md).

A unit that raises is that unit's failure: its :class:`Outcome` holds the error (the exception's type
and message, or the worker's death), the other units go on, and the caller reports it. The progress
callback is called in this process once per finished unit, in completion order: one bar over all the
workers.

Local processes are forked where the platform can (the parent's imports are inherited, so a worker
starts in milliseconds), spawned elsewhere. Dask is the optional extra ``hilnav[cluster]``
(``distributed``); ``--dask local`` starts a ``distributed.LocalCluster`` of ``--jobs`` single-threaded
worker processes for the run, any other address is a running scheduler (``tcp://host:8786``).
"""

from __future__ import annotations

import argparse
import multiprocessing
import os
import traceback
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from typing import Any

#: the most local worker processes --jobs takes (a typo such as 1000 would fork a thousand)
MAX_JOBS = 256
#: the Dask extra, named in the error a user sees without it
DASK_MISSING = "--dask needs the distributed package: pip install 'hilnav[cluster]'"


def default_jobs() -> int:
    """The cores this process may run on (its affinity mask, not the machine's count)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not every platform has an affinity mask
        return max(1, os.cpu_count() or 1)


@dataclass(frozen=True)
class Engine:
    """Where units run: ``jobs`` local processes (1: in this process), or the Dask scheduler at ``dask``
    (``"local"``: a LocalCluster of ``jobs`` workers started for the run)."""

    jobs: int = 1
    dask: str | None = None

    def __post_init__(self) -> None:
        if not 1 <= self.jobs <= MAX_JOBS:
            raise ValueError(f"jobs must be within [1, {MAX_JOBS}], got {self.jobs}")

    @property
    def workers(self) -> int:
        """How many units run at once here (a remote cluster's size is its own: 0, unknown)."""
        return 0 if self.dask not in (None, "local") else self.jobs

    def describe(self) -> dict[str, Any]:
        return {"jobs": self.jobs, "dask": self.dask}


@dataclass(frozen=True)
class Outcome:
    """One unit's result, or why it has none."""

    value: Any = None
    error: str | None = None

    @property
    def ok(self) -> bool:
        return self.error is None


def _jobs(text: str) -> int:
    try:
        n = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"--jobs {text!r}: expected a whole number of processes, e.g. 2") from None
    if not 1 <= n <= MAX_JOBS:
        raise argparse.ArgumentTypeError(f"--jobs {n}: must be within [1, {MAX_JOBS}]")
    return n


def add_engine_arguments(parser: argparse.ArgumentParser) -> None:
    """``--jobs`` and ``--dask``, the same on every command that runs units."""
    parser.add_argument("--jobs", type=_jobs, default=None, metavar="N",
                        help=f"local worker processes (default: the cores available, {default_jobs()} here; "
                             "1 runs in this process); the results do not depend on it")
    parser.add_argument("--dask", metavar="ADDRESS", default=None,
                        help="run the units on a Dask cluster: a scheduler address (tcp://host:8786) or "
                             "'local' for a LocalCluster of --jobs workers (pip install 'hilnav[cluster]'); "
                             "the workers read the logs from the paths or URLs given, which they must reach")


def engine_from_args(args: argparse.Namespace) -> Engine:
    return Engine(jobs=args.jobs or default_jobs(), dask=args.dask)


def _call(fn: Callable[[Any], Any], item: Any) -> tuple[bool, Any]:
    """Run one unit, its exception turned into the unit's error (it never escapes a worker)."""
    try:
        return True, fn(item)
    except Exception as exc:
        where = traceback.extract_tb(exc.__traceback__)[-1]
        return False, f"{type(exc).__name__}: {exc} (at {os.path.basename(where.filename)}:{where.lineno})"


def _outcome(pair: tuple[bool, Any]) -> Outcome:
    ok, value = pair
    return Outcome(value=value) if ok else Outcome(error=str(value))


def run_units(fn: Callable[[Any], Any], items: Sequence[Any], engine: Engine,
              progress: Callable[[str], None] | None = None,
              labels: Sequence[str] | None = None) -> list[Outcome]:
    """``fn(item)`` for every item, on ``engine``; the outcomes in the order of ``items``.

    ``fn`` and the items must pickle for anything but ``Engine(jobs=1)`` (a module-level function,
    or a functools.partial of one). ``progress(label)`` after each unit, ``labels`` one per item
    (default: the item's index)."""
    results: list[Outcome] = [Outcome(error="not run")] * len(items)
    for i, outcome in iter_units(fn, items, engine, progress, labels):
        results[i] = outcome
    return results


def iter_units(fn: Callable[[Any], Any], items: Sequence[Any], engine: Engine,
               progress: Callable[[str], None] | None = None,
               labels: Sequence[str] | None = None) -> Iterator[tuple[int, Outcome]]:
    """:func:`run_units` as the units finish: ``(index, outcome)`` once per item, in completion order,
    so that a caller can reduce and drop each result instead of holding them all (the items are
    handed out in their order, so they finish in about that order). Nothing here keeps an outcome
    after yielding it."""
    names = list(labels) if labels is not None else [str(i) for i in range(len(items))]
    if len(names) != len(items):
        raise ValueError(f"{len(names)} labels for {len(items)} units")
    if not items:
        return
    if engine.dask is not None:
        yield from _run_dask(fn, items, engine, progress, names)
    elif engine.jobs == 1 or len(items) == 1:
        for i, (item, name) in enumerate(zip(items, names, strict=True)):
            outcome = _outcome(_call(fn, item))
            if progress is not None:
                progress(name)
            yield i, outcome
    else:
        yield from _run_pool(fn, items, engine.jobs, progress, names)


def _context() -> Any:
    return multiprocessing.get_context("fork" if "fork" in multiprocessing.get_all_start_methods() else "spawn")


def _run_pool(fn: Callable[[Any], Any], items: Sequence[Any], jobs: int,
              progress: Callable[[str], None] | None, names: list[str]) -> Iterator[tuple[int, Outcome]]:
    broken: list[int] = []
    with ProcessPoolExecutor(max_workers=min(jobs, len(items)), mp_context=_context()) as pool:
        index: dict[Future[tuple[bool, Any]], int] = {pool.submit(_call, fn, item): i for i, item in enumerate(items)}
        pending = set(index)
        while pending:
            done, pending = wait(pending, return_when=FIRST_COMPLETED)
            for fut in done:
                i = index.pop(fut)  # the future (and its result) is not kept past this unit
                try:
                    outcome = _outcome(fut.result())
                except BrokenProcessPool:  # a worker died (killed, out of memory): the pool is lost
                    broken.append(i)
                    continue
                except Exception as exc:  # the result did not pickle back
                    outcome = Outcome(error=f"{type(exc).__name__}: {exc}")
                if progress is not None:
                    progress(names[i])
                yield i, outcome
            del done
    # a dead worker takes the pool's unfinished units with it: each runs again in a worker of its own,
    # so that only the unit that kills its worker fails
    for i in sorted(broken):
        with ProcessPoolExecutor(max_workers=1, mp_context=_context()) as alone:
            try:
                outcome = _outcome(alone.submit(_call, fn, items[i]).result())
            except BrokenProcessPool as exc:
                outcome = Outcome(error=f"the worker process died: {exc}")
            except Exception as exc:
                outcome = Outcome(error=f"{type(exc).__name__}: {exc}")
        if progress is not None:
            progress(names[i])
        yield i, outcome


def _run_dask(fn: Callable[[Any], Any], items: Sequence[Any], engine: Engine,
              progress: Callable[[str], None] | None, names: list[str]) -> Iterator[tuple[int, Outcome]]:
    try:
        from distributed import Client, LocalCluster, as_completed
    except ImportError:
        raise RuntimeError(DASK_MISSING) from None
    cluster = None
    if engine.dask == "local":
        cluster = LocalCluster(n_workers=engine.jobs, threads_per_worker=1, processes=True,
                               dashboard_address=":0")
    try:
        with Client(cluster if cluster is not None else engine.dask) as client:
            futures = [client.submit(_call, fn, item, pure=False) for item in items]
            index = {fut.key: i for i, fut in enumerate(futures)}
            seen: set[int] = set()
            for fut in as_completed(futures):
                i = index[fut.key]
                futures[i] = None  # the cluster may drop the result once it is collected
                try:
                    outcome = _outcome(fut.result())
                except Exception as exc:  # the worker died more often than the scheduler retries
                    outcome = Outcome(error=f"{type(exc).__name__}: {exc}")
                seen.add(i)
                if progress is not None:
                    progress(names[i])
                yield i, outcome
            for i in range(len(items)):
                if i not in seen:
                    yield i, Outcome(error="not run")
    finally:
        if cluster is not None:
            cluster.close()


__all__ = ["DASK_MISSING", "Engine", "Outcome", "add_engine_arguments", "default_jobs", "engine_from_args",
           "iter_units", "run_units"]
