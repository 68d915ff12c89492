"""Where a campaign's runs execute: in this process, on a local process pool, or on Dask.

Each backend maps :func:`~.runs.execute` over the pending tasks and yields the records
as they finish (in any order; the coordinator stores each at once and aggregates in
index order, so the order never shows in the results). No scheduler of our own: the
pool is :class:`concurrent.futures.ProcessPoolExecutor` (``forkserver`` processes, which
stay safe when the coordinator has threads, e.g. a Dask client), the distributed backend
is ``distributed.Client``.

The shared artefacts reach the workers once each: through the pool's initializer, or
``Client.scatter(..., broadcast=True)`` whose future every task receives.
"""

from __future__ import annotations

import multiprocessing
import os
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from typing import Any, Iterator, Literal

from ..errors import ConfigError
from .runs import SharedArtefacts, execute, install
from .spec import RunTask

__all__ = ["Backend", "BACKENDS", "default_workers", "run_serial", "run_pool", "connect", "run_dask"]

Backend = Literal["serial", "pool", "dask"]
BACKENDS: tuple[Backend, ...] = ("serial", "pool", "dask")


def default_workers() -> int:
    """All cores this process may use."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


def run_serial(tasks: tuple[RunTask, ...], artefacts: SharedArtefacts | None) -> Iterator[dict]:
    """One run after another in this process."""
    install(artefacts)
    for task in tasks:
        yield execute(task, artefacts)


def run_pool(tasks: tuple[RunTask, ...], artefacts: SharedArtefacts | None, workers: int) -> Iterator[dict]:
    """A local pool of ``workers`` processes; at most ``2 * workers`` tasks are queued at a time.

    On any exception (``KeyboardInterrupt`` included) the queued tasks are cancelled and
    the workers stopped; runs already yielded stay yielded.
    """
    context = multiprocessing.get_context("forkserver")
    context.set_forkserver_preload(["rapq_verify.campaign.runs"])
    executor = ProcessPoolExecutor(max_workers=workers, mp_context=context, initializer=install,
                                   initargs=(artefacts,))
    queue = iter(tasks)
    running: set = set()
    try:
        while True:
            while len(running) < 2 * workers:
                task = next(queue, None)
                if task is None:
                    break
                running.add(executor.submit(execute, task, None))
            if not running:
                break
            finished, running = wait(running, return_when=FIRST_COMPLETED)
            for future in finished:
                yield future.result()
    except BaseException:
        for future in running:
            future.cancel()
        for process in list(getattr(executor, "_processes", {}).values()):
            process.terminate()          # a run in progress is abandoned; its result was never stored
        executor.shutdown(wait=False, cancel_futures=True)
        raise
    executor.shutdown(wait=True)


def connect(scheduler: str, timeout_s: float = 30.0) -> Any:
    """A ``distributed.Client`` of the scheduler at ``scheduler`` (``tcp://HOST:PORT``).

    Raises
    ------
    ConfigError
        No scheduler answers there within ``timeout_s``.
    """
    from distributed import Client

    try:
        return Client(scheduler, timeout=f"{timeout_s}s", set_as_default=False)
    except (OSError, TimeoutError, ValueError, TypeError) as err:
        raise ConfigError("--scheduler", scheduler,
                          f"the address of a running Dask scheduler, tcp://HOST:PORT ({type(err).__name__}: {err})") \
            from None


def run_dask(tasks: tuple[RunTask, ...], artefacts: SharedArtefacts | None, client: Any, token: str) -> Iterator[dict]:
    """The workers of the Dask ``client``'s scheduler; ``token`` makes this invocation's task keys unique.

    The workers must have this package installed (same versions: every record carries its
    worker's versions and the coordinator refuses a mismatch). A worker may run several
    threads: the only state runs share in a process, the compiled-program cache, is
    locked. On any exception the submitted tasks are cancelled.
    """
    from distributed import as_completed

    futures: list = []
    try:
        shared = client.scatter(artefacts, broadcast=True, hash=False) if artefacts is not None else None
        futures = client.map(execute, tasks, artefacts=shared, pure=False,
                             key=[f"rapq-verify-{token[:12]}-{task.key}" for task in tasks])
        for future in as_completed(futures, loop=client.loop):
            yield future.result()
    except BaseException:
        if futures:
            client.cancel(futures)
        raise
