"""Run the benchmark's tasks and the soak's rollouts on Dask distributed.

``--scheduler ADDRESS`` on ``python -m jointshield.bench`` and ``python -m jointshield.bench.soak``
sends the work to the Dask scheduler at ``ADDRESS`` (``tcp://host:8786``: start ``dask scheduler``
on one machine and ``dask worker tcp://host:8786 --nthreads 1`` on every machine that has the
project installed); ``--scheduler local`` starts a :class:`distributed.LocalCluster` of ``--jobs``
worker processes on this machine (loopback only) for the run. Without ``--scheduler`` the runner
keeps its own process pool (:func:`~jointshield.bench.runner.execute_tasks`) and needs no Dask.

The rows come back to the process that runs the command, which streams them into the same
resumable ``results.csv`` as the local pool, so a run can be resumed locally or on another
cluster. Each task keeps its wall-clock budget on the workers: the cooperative one of
:func:`~jointshield.bench.runner.run_task` (it runs there unchanged), and the watchdog behind it,
which here restarts the worker (through its nanny) that still runs a task
:data:`~jointshield.bench.runner.KILL_GRACE` seconds past its budget and records the task as
timed out; the other tasks that worker held are run again elsewhere. A task whose worker dies
more often than the scheduler allows (``distributed.scheduler.allowed-failures``) is recorded as
an error.
"""

from __future__ import annotations

import time
import uuid
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from typing import Any, TypeVar

from ..errors import ConfigurationError
from .runner import KILL_GRACE, POLL, Task, failed_rows, run_task

__all__ = [
    "LOCAL",
    "connect",
    "execute_on_cluster",
    "map_on_cluster",
    "worker_count",
]

#: The ``--scheduler`` value that starts a local cluster for the run.
LOCAL = "local"
#: Prefix of the event topic on which workers say which task they started.
TOPIC = "jointshield-started"
#: How long [s] to wait for a scheduler to answer, or for a restarted worker to come back.
CONNECT_TIMEOUT = 30.0

T = TypeVar("T")
R = TypeVar("R")


def _distributed() -> Any:
    """The ``dask.distributed`` module, or a :class:`ConfigurationError` saying how to install it."""
    try:
        import dask.distributed as dd
    except ImportError as exc:
        raise ConfigurationError(
            "--scheduler needs Dask distributed: pip install 'jointshield[bench]' (or 'dask[distributed]')"
        ) from exc
    return dd


@contextmanager
def connect(scheduler: str, jobs: int, timeout: float = CONNECT_TIMEOUT) -> Iterator[Any]:
    """A :class:`distributed.Client` of the scheduler at ``scheduler`` (``tcp://host:port``,
    reached within ``timeout`` [s]), or for :data:`LOCAL`, of a local cluster of ``jobs``
    single-threaded worker processes on the loopback interface, closed (with its cluster) on exit.
    """
    if not scheduler:
        raise ConfigurationError(
            f"scheduler must be {LOCAL!r} or an address such as tcp://host:8786; got {scheduler!r}"
        )
    if jobs < 1:
        raise ConfigurationError(f"jobs must be >= 1; got {jobs}")
    dd = _distributed()
    if scheduler == LOCAL:
        cluster = dd.LocalCluster(
            n_workers=jobs, threads_per_worker=1, processes=True, host="127.0.0.1", dashboard_address=None
        )
        try:
            with dd.Client(cluster) as client:
                yield client
        finally:
            cluster.close()
        return
    try:
        client = dd.Client(scheduler, timeout=timeout)
    except (OSError, TimeoutError, ValueError) as exc:
        raise ConfigurationError(f"cannot reach the Dask scheduler at {scheduler!r}: {exc}") from exc
    with client:
        yield client


def worker_count(client: Any) -> int:
    """Worker threads of the cluster (the tasks it runs at once)."""
    return int(sum(client.nthreads().values()))


def _run_logged(topic: str, index: int, task: Task) -> list[dict[str, str]]:
    """:func:`~jointshield.bench.runner.run_task` on a worker, first telling the client, on the
    event topic ``topic``, which worker started task ``index``.
    """
    from dask.distributed import get_worker

    worker = get_worker()
    worker.log_event(topic, {"index": index, "worker": worker.address})
    return run_task(task)


def _started(client: Any, topic: str, seen: set[tuple[float, int]]) -> list[tuple[int, str]]:
    """The ``(task index, worker address)`` of the start events not in ``seen`` (which gains them;
    the scheduler keeps only the latest events of a topic, so they are told apart by time and task).
    """
    out = []
    for stamp, msg in client.get_events(topic):
        key = (float(stamp), int(msg["index"]))
        if key not in seen:
            seen.add(key)
            out.append((key[1], str(msg["worker"])))
    return out


def _outcome(fut: Any, task: Task) -> list[dict[str, str]]:
    """The rows of a finished future: its result, or error rows naming what went wrong."""
    if fut.status == "finished":
        return list(fut.result())
    if fut.status != "error":  # cancelled or lost by the scheduler
        return failed_rows(task, "error", f"the scheduler dropped the task (status {fut.status!r})")
    exc = fut.exception()
    if type(exc).__name__ == "KilledWorker":
        return failed_rows(task, "error", "the worker process died (more often than the scheduler retries)")
    return failed_rows(task, "error", f"{type(exc).__name__}: {exc}")


def _kill(client: Any, fut: Any, worker: str, task: Task, age: float) -> list[dict[str, str]]:
    """Cancel a task past its budget, restart the worker running it; its timeout rows."""
    client.cancel([fut], force=True)
    note = f"killed: still running {age:.3g} s after it started (task budget {task.timeout:g} s)"
    try:
        status = client.restart_workers([worker], timeout=CONNECT_TIMEOUT, raise_for_error=False)
    except Exception as exc:  # noqa: BLE001 - the rows are recorded whatever the restart did
        status = {worker: f"{type(exc).__name__}: {exc}"}
    if status.get(worker) not in ("OK", None):
        note += f"; restarting worker {worker} gave {status.get(worker)!r} (it may still be busy)"
    return failed_rows(task, "timeout", note)


def execute_on_cluster(
    client: Any, tasks: Sequence[Task], kill_after: Callable[[Task], float] | None = None
) -> Iterator[tuple[Task, list[dict[str, str]]]]:
    """Run ``tasks`` on the cluster of ``client``; yields ``(task, rows)`` as each one ends.

    The counterpart of :func:`~jointshield.bench.runner.execute_tasks`: a task still running
    ``kill_after(task)`` seconds (default: its budget plus
    :data:`~jointshield.bench.runner.KILL_GRACE`) after its worker said it started is
    cancelled, its worker restarted, and it is reported as timed out; a task that raised, or
    whose worker kept dying, is reported as an error.
    """
    limit = kill_after or (lambda t: t.timeout + KILL_GRACE)
    topic = f"{TOPIC}-{uuid.uuid4().hex}"
    run = topic.rsplit("-", 1)[1]
    futures = {
        client.submit(_run_logged, topic, i, t, key=f"jointshield-task-{run}-{i}", pure=False): i
        for i, t in enumerate(tasks)
    }
    by_index = {i: f for f, i in futures.items()}
    started: dict[int, tuple[str, float]] = {}
    seen: set[tuple[float, int]] = set()
    try:
        while futures:
            for i, worker in _started(client, topic, seen):  # run again after a restart: a new clock
                started[i] = (worker, time.monotonic())
            done = [f for f in futures if f.done()]
            for fut in done:
                i = futures.pop(fut)
                yield tasks[i], _outcome(fut, tasks[i])
            now = time.monotonic()
            running = [(i, w, now - t0) for i, (w, t0) in started.items() if by_index[i] in futures]
            for i, worker, age in running:
                if age > limit(tasks[i]):
                    futures.pop(by_index[i])
                    yield tasks[i], _kill(client, by_index[i], worker, tasks[i], age)
            if not done and futures:
                time.sleep(POLL)
    finally:
        if futures:
            client.cancel(list(futures), force=True)


def _call_chunk(fn: Callable[[T], R], chunk: Sequence[T]) -> list[R]:
    return [fn(x) for x in chunk]


def map_on_cluster(client: Any, fn: Callable[[T], R], items: Sequence[T], chunk: int = 8) -> list[R]:
    """``[fn(x) for x in items]`` on the cluster of ``client``, ``chunk`` items a task, in order."""
    if chunk < 1:
        raise ConfigurationError(f"chunk must be >= 1; got {chunk}")
    chunks = [list(items[k : k + chunk]) for k in range(0, len(items), chunk)]
    futures = [client.submit(_call_chunk, fn, c, pure=False) for c in chunks]
    out: list[R] = []
    for part in client.gather(futures):
        out.extend(part)
    return out
