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

import ctypes
import ipaddress
import multiprocessing
import os
import re
import signal
import socket
import time
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from typing import Any, Iterable, Iterator, Literal

from ..errors import ConfigError
from .runs import SharedArtefacts, execute, install
from .spec import RunTask

__all__ = ["Backend", "BACKENDS", "default_workers", "chunk_size", "execute_chunk", "run_serial", "run_pool", "connect", "run_dask", "parse_address",
           "probe", "die_with_parent"]

Backend = Literal["serial", "pool", "dask"]
BACKENDS: tuple[Backend, ...] = ("serial", "pool", "dask")


#: Pending runs per pool worker below which one more worker does not pay: a worker's
#: start (imports, FCL and LQR set-up, its first run: 3-4 s measured here) costs about as
#: much as 8 runs of Example 1 (0.4-0.5 s each), so a second worker gains only from about
#: twice that; 16 leaves a margin (measured: 8 runs, pool of 2 against serial 11.0 / 12.3 s
#: against 13.3 / 11.9 s; 100 runs 43.9 s against 52.8 s).
RUNS_PER_WORKER = 16


def default_workers(pending_runs: int | None = None) -> int:
    """The pool's size: all cores this process may use, or for ``pending_runs`` as many as
    keep at least :data:`RUNS_PER_WORKER` runs each (1, i.e. serial, for a small campaign),
    so that the pool is never slower than running serially."""
    try:
        cores = max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        cores = max(1, os.cpu_count() or 1)
    if pending_runs is None:
        return cores
    return min(cores, max(1, int(pending_runs) // RUNS_PER_WORKER))


def run_serial(tasks: Iterable[RunTask], artefacts: SharedArtefacts | None) -> Iterator[dict]:
    """One run after another in this process."""
    install(artefacts)
    for task in tasks:
        yield execute(task, artefacts)


_PR_SET_PDEATHSIG = 1


def die_with_parent(parent_pid: int) -> None:
    """Have the kernel kill this process (SIGKILL) when its parent dies (Linux ``prctl``); if the
    parent ``parent_pid`` is already gone, exit now. A no-op where ``prctl`` is missing."""
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(_PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)
    except (OSError, AttributeError):  # pragma: no cover - not Linux
        return
    if os.getppid() != parent_pid:
        os._exit(1)


def _pool_worker_start(coordinator_pid: int, artefacts: SharedArtefacts | None) -> None:
    """A pool worker's initializer: die with the forkserver (which dies with the coordinator), then install."""
    die_with_parent(os.getppid())
    if not _alive(coordinator_pid):
        os._exit(1)
    install(artefacts)


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # pragma: no cover
        return True
    return True


#: Most runs in one task of the pool: a chunk's records are stored when it ends, so a chunk is
#: what an interrupted campaign may have to run again.
MAX_CHUNK = 4


def chunk_size(n_tasks: int, workers: int) -> int:
    """Runs per pool task: about four tasks per worker (fewer round trips to the coordinator, and
    work left to balance the workers at the end), at most :data:`MAX_CHUNK`."""
    return max(1, min(MAX_CHUNK, n_tasks // (4 * max(1, workers))))


def execute_chunk(tasks: tuple[RunTask, ...]) -> list[dict]:
    """:func:`~.runs.execute` of each task of a chunk, in order (a pool worker's unit of work)."""
    return [execute(task, None) for task in tasks]


def run_pool(tasks: Iterable[RunTask], artefacts: SharedArtefacts | None, workers: int) -> Iterator[dict]:
    """A local pool of ``workers`` processes running chunks of tasks (:func:`chunk_size`); at most
    ``2 * workers`` chunks are queued at a time.

    On any exception (``KeyboardInterrupt`` included) the queued tasks are cancelled and
    the workers stopped; runs already yielded stay yielded.
    """
    context = multiprocessing.get_context("forkserver")
    # the forkserver imports _orphans first: it dies with this process, and its workers with it; _warm
    # fills once, for every worker it forks, what a first run would (python-control's import)
    context.set_forkserver_preload(["rapq_verify.campaign._orphans", "rapq_verify.campaign.runs",
                                    "rapq_verify.campaign._warm"])
    executor = ProcessPoolExecutor(max_workers=workers, mp_context=context, initializer=_pool_worker_start,
                                   initargs=(os.getpid(), artefacts))
    batch = tuple(tasks)
    size = chunk_size(len(batch), workers)
    queue = iter([batch[i:i + size] for i in range(0, len(batch), size)])
    running: set = set()
    try:
        while True:
            while len(running) < 2 * workers:
                chunk = next(queue, None)
                if chunk is None:
                    break
                running.add(executor.submit(execute_chunk, chunk))
            if not running:
                break
            finished, running = wait(running, return_when=FIRST_COMPLETED)
            for future in finished:
                yield from future.result()
    except BaseException:
        for future in running:
            future.cancel()
        for process in list(getattr(executor, "_processes", {}).values()):
            process.terminate()          # a run in progress is abandoned; its result was never stored
        executor.shutdown(wait=False, cancel_futures=True)
        raise
    executor.shutdown(wait=True)


_HOST = re.compile(r"(?:[A-Za-z0-9](?:[A-Za-z0-9-]{0,61}[A-Za-z0-9])?)(?:\.[A-Za-z0-9](?:[A-Za-z0-9-]{0,61}"
                   r"[A-Za-z0-9])?)*")
_EXPECTED = "a Dask scheduler address tcp://HOST:PORT (HOST a name, an IPv4 or [IPv6] address; PORT 1-65535)"


def parse_address(scheduler: object) -> tuple[str, int]:
    """``(host, port)`` of a scheduler address ``tcp://HOST:PORT``, checked before any connection.

    Raises
    ------
    ConfigError
        Not such an address (another scheme, no port, a port out of range, a malformed host).
    """
    if not isinstance(scheduler, str) or len(scheduler) > 300 or not scheduler.isprintable():
        raise ConfigError("--scheduler", scheduler, _EXPECTED)
    scheme, sep, rest = scheduler.partition("://")
    if not sep or scheme != "tcp":
        raise ConfigError("--scheduler", scheduler, _EXPECTED + " (the scheme must be tcp://)")
    host, colon, port_text = rest.rpartition(":")
    if not colon or not port_text.isdigit() or not port_text.isascii() or not 1 <= int(port_text) <= 65535:
        raise ConfigError("--scheduler", scheduler, _EXPECTED + " (a port 1-65535 is required)")
    if host.startswith("[") and host.endswith("]"):
        try:
            ipaddress.IPv6Address(host[1:-1])
        except ValueError:
            raise ConfigError("--scheduler", scheduler, _EXPECTED + " (a malformed IPv6 address)") from None
        return host[1:-1], int(port_text)
    if not host or len(host) > 253 or not _HOST.fullmatch(host):
        raise ConfigError("--scheduler", scheduler, _EXPECTED + " (a malformed host)")
    return host, int(port_text)


def probe(scheduler: str, timeout_s: float) -> None:
    """Check within ``timeout_s`` (connection and handshake together) that a Dask scheduler listens at
    ``scheduler``: a Dask server speaks first, sending its handshake (a length-prefixed frame of its
    ``compression`` and ``pickle-protocol``); an HTTP server or a silent port sends nothing. The socket is
    closed before returning, and no Dask client exists yet, so nothing is left to collect.

    Raises
    ------
    ConfigError
        Nothing listens there, something else does, or no handshake came within ``timeout_s``.
    """
    host, port = parse_address(scheduler)
    deadline = time.monotonic() + timeout_s

    def remaining() -> float:
        left = deadline - time.monotonic()
        if left <= 0:
            raise TimeoutError
        return left

    def read(sock: socket.socket, n: int) -> bytes:
        data = b""
        while len(data) < n:
            sock.settimeout(remaining())
            chunk = sock.recv(n - len(data))
            if not chunk:
                raise ConnectionError("the connection was closed before a Dask handshake")
            data += chunk
        return data

    try:
        with socket.create_connection((host, port), timeout=timeout_s) as sock:
            total = int.from_bytes(read(sock, 8), "little")
            if not 16 <= total <= _MAX_HANDSHAKE:
                raise ConnectionError(f"the server's first message is not a Dask handshake (length {total})")
            payload = read(sock, total)
    except TimeoutError:
        raise ConfigError("--scheduler", scheduler, f"a Dask scheduler answering within {timeout_s:g} s (no "
                                                    "handshake came: is something else listening there?)") from None
    except OSError as err:
        raise ConfigError("--scheduler", scheduler, f"the address of a running Dask scheduler "
                                                    f"({err.strerror or ' '.join(str(err).split())[:160]})") from None
    n_frames = int.from_bytes(payload[:8], "little")
    if not 1 <= n_frames <= 16 or b"compression" not in payload:
        raise ConfigError("--scheduler", scheduler, "the address of a Dask scheduler (something else answered)")


_MAX_HANDSHAKE = 1 << 20


def connect(scheduler: str, timeout_s: float = 30.0) -> Any:
    """A ``distributed.Client`` of the scheduler at ``scheduler`` (``tcp://HOST:PORT``).

    The address is parsed first (:func:`parse_address`) and the scheduler probed
    (:func:`probe`, bounded by ``timeout_s`` with the handshake), so a malformed address or a
    port where no scheduler answers fails in one line, without a hang or a client left to
    be collected.

    Raises
    ------
    ConfigError
        A malformed address, or no scheduler answers there within ``timeout_s``.
    """
    parse_address(scheduler)
    probe(scheduler, timeout_s)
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
