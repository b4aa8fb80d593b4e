"""Where trials run: in this process, in local worker processes, or on a Dask cluster.

Every engine runs the same function, :func:`execute_trial`, on a :class:`TrialTask` and hands
back a :class:`TrialPayload`; only the main process writes to the run directory, so a Dask worker
on another machine needs no access to it (the content cache is per machine unless its directory
is shared). A trial's result depends on its task alone (config, key, seed, upstream tables), never
on the engine or the worker count.
"""

from __future__ import annotations

import concurrent.futures as cf
import json
import multiprocessing
import os
import sys
import threading
import time
import traceback
from collections.abc import Iterable
from dataclasses import dataclass, field
from functools import lru_cache
from typing import Any

import pandas as pd
from pydantic import TypeAdapter

from studies.cache import ContentCache
from studies.provenance import peak_rss_mb
from studies.registry import get_study
from studies.study import TrialContext, TrialOutput

__all__ = [
    "DaskEngine",
    "Engine",
    "EngineError",
    "ProcessEngine",
    "SerialEngine",
    "TrialPayload",
    "TrialTask",
    "execute_trial",
    "make_engine",
    "parse_cluster",
]

_THREAD_VARIABLES = ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS")


class EngineError(ValueError):
    """An engine cannot start (a Dask scheduler that does not answer)."""


@dataclass(frozen=True)
class TrialTask:
    """One trial to run: everything its result depends on, and where its cache lives."""

    study: str
    config: dict[str, Any]
    stage: str
    key: dict[str, Any]
    seed: int
    tid: str
    upstream: dict[str, pd.DataFrame] = field(default_factory=dict)
    cache_dir: str | None = None


@dataclass(frozen=True)
class TrialPayload:
    """A trial's outcome: its tables and artifacts, or its error."""

    tid: str
    ok: bool
    tables: dict[str, pd.DataFrame]
    artifacts: dict[str, bytes]
    wall_time_s: float
    worker_peak_rss_mb: float
    worker_pid: int
    cpu_time_s: float = 0.0
    cache_hits: int = 0
    cache_misses: int = 0
    error: str | None = None
    traceback: str | None = None
    lost: bool = False
    """The engine lost the trial (its worker died), as opposed to the trial raising."""


def limit_threads() -> None:
    """One BLAS/OpenMP thread per worker: trials are small and the workers fill the cores."""
    for name in _THREAD_VARIABLES:
        os.environ[name] = "1"
    torch = sys.modules.get("torch")
    if torch is not None and torch.get_num_threads() != 1:
        torch.set_num_threads(1)


@lru_cache(maxsize=8)
def _config_of(study_name: str, config_json: str) -> Any:
    study = get_study(study_name)
    return TypeAdapter(study.config_class).validate_json(config_json, strict=True)


def _checked_tables(study: Any, task: TrialTask, output: Any) -> dict[str, pd.DataFrame]:
    """The output's tables with the trial key's columns filled in, checked against the schemas."""
    if not isinstance(output, TrialOutput):
        raise TypeError(
            f"stage {task.stage!r} returned {type(output).__name__}, expected a TrialOutput"
        )
    tables = {}
    for name, frame in output.tables.items():
        schema = study.schema(name)
        frame = frame.copy()
        for column, value in task.key.items():
            if column not in schema.column_names:
                continue
            if column not in frame.columns:
                frame[column] = value
            elif len(frame) and not (frame[column] == value).all():
                raise ValueError(
                    f"table {name}: column {column!r} disagrees with the trial key ({value!r})"
                )
        tables[name] = schema.validate(frame, check_keys=True).reset_index(drop=True)
    for rel, data in output.artifacts.items():
        if not isinstance(data, bytes):
            raise TypeError(f"artifact {rel!r} must be bytes, got {type(data).__name__}")
    return tables


def execute_trial(task: TrialTask) -> TrialPayload:
    """Run one trial (in whatever process the engine chose); never raises for a trial's error."""
    limit_threads()
    start, cpu_start = time.perf_counter(), time.process_time()
    cache = ContentCache(task.cache_dir) if task.cache_dir else None
    try:
        study = get_study(task.study)
        config = _config_of(task.study, json.dumps(task.config, sort_keys=True))
        context = TrialContext(seed=task.seed, upstream=task.upstream, cache=cache)
        output = study.stage(task.stage).run(config, dict(task.key), context)
        tables = _checked_tables(study, task, output)
        artifacts = dict(output.artifacts)
        ok, error, trace = True, None, None
    except Exception as err:  # a trial's failure is recorded, it does not stop the others
        tables, artifacts = {}, {}
        ok, error, trace = False, f"{type(err).__name__}: {err}", traceback.format_exc()
    return TrialPayload(
        tid=task.tid,
        ok=ok,
        tables=tables,
        artifacts=artifacts,
        wall_time_s=time.perf_counter() - start,
        # One thread per worker (limit_threads), so on an idle core CPU time is the wall time;
        # on a loaded machine it stays near what the trial costs while the wall time grows.
        cpu_time_s=time.process_time() - cpu_start,
        worker_peak_rss_mb=peak_rss_mb(),
        worker_pid=os.getpid(),
        cache_hits=cache.hits if cache else 0,
        cache_misses=cache.misses if cache else 0,
        error=error,
        traceback=trace,
    )


class Engine:
    """Runs tasks; ``submit`` returns a future, ``wait`` returns the finished ones of a set."""

    name = "engine"
    workers = 1

    @property
    def max_in_flight(self) -> int:
        """Tasks the runner keeps submitted at once: one queued behind each running one, so that
        no worker waits while the runner stores a result (the serial engine runs on submit)."""
        return 1 if isinstance(self, SerialEngine) else 2 * self.workers

    def submit(self, task: TrialTask) -> Any:
        raise NotImplementedError

    def wait(self, futures: Iterable[Any]) -> set[Any]:
        done, _ = cf.wait(list(futures), return_when=cf.FIRST_COMPLETED)
        return set(done)

    def result(self, future: Any, task: TrialTask) -> TrialPayload:
        """The trial's payload; a trial whose worker died (killed, out of memory) or whose
        result the engine lost is a failed trial with the reason, not an error of the run, so
        the other trials go on and a rerun retries it."""
        try:
            return future.result()
        except Exception as err:  # execute_trial never raises: this is the engine's failure
            self._lost_worker()
            return TrialPayload(
                tid=task.tid,
                ok=False,
                tables={},
                artifacts={},
                wall_time_s=0.0,
                worker_peak_rss_mb=0.0,
                worker_pid=-1,
                error=(
                    f"the worker running this trial was lost ({type(err).__name__}: {err}); it "
                    "was killed or ran out of memory, or the engine failed; rerun to retry"
                ),
                traceback="".join(traceback.format_exception(err)),
                lost=True,
            )

    def _lost_worker(self) -> None:
        """Called when a result was lost; an engine that must start afresh does it here."""

    def close(self, *, cancel: bool = False) -> None:
        """Release the workers (``cancel``: drop tasks not yet started)."""

    def describe(self) -> dict[str, Any]:
        return {"engine": self.name, "workers": self.workers}


class SerialEngine(Engine):
    """Runs each task in this process when it is submitted."""

    name = "serial"

    def submit(self, task: TrialTask) -> cf.Future:
        future: cf.Future = cf.Future()
        future.set_result(execute_trial(task))
        return future


def _exit_with_parent(parent: int, interval_s: float = 0.5) -> None:
    """End this worker when the process that started it is gone: a runner killed by SIGKILL
    cannot shut its pool down, and its workers would wait on the task queue for ever."""
    while os.getppid() == parent:
        time.sleep(interval_s)
    os._exit(1)


def _init_worker(parent: int) -> None:
    limit_threads()
    threading.Thread(target=_exit_with_parent, args=(parent,), daemon=True).start()


class ProcessEngine(Engine):
    """A pool of ``workers`` local processes (spawned, one BLAS thread each)."""

    name = "processes"

    def __init__(self, workers: int) -> None:
        self.workers = workers
        self._pool = self._new_pool()
        self._broken = False

    def _new_pool(self) -> cf.ProcessPoolExecutor:
        return cf.ProcessPoolExecutor(
            max_workers=self.workers,
            mp_context=multiprocessing.get_context("spawn"),
            initializer=_init_worker,
            initargs=(os.getpid(),),
        )

    def submit(self, task: TrialTask) -> cf.Future:
        if self._broken:
            # A worker that dies breaks the whole pool (every pending future fails with it);
            # the trials after it get a fresh one.
            self._pool.shutdown(wait=False, cancel_futures=True)
            self._pool, self._broken = self._new_pool(), False
        return self._pool.submit(execute_trial, task)

    def _lost_worker(self) -> None:
        self._broken = True

    def close(self, *, cancel: bool = False) -> None:
        self._pool.shutdown(wait=not cancel, cancel_futures=cancel)


class DaskEngine(Engine):
    """A Dask distributed client: a new ``LocalCluster`` of N workers, or a running scheduler."""

    name = "dask"

    def __init__(self, address: str | None = None, *, local_workers: int | None = None) -> None:
        from distributed import Client, LocalCluster

        self._cluster = None
        if address is None:
            self._cluster = LocalCluster(
                n_workers=local_workers,
                threads_per_worker=1,
                processes=True,
                dashboard_address=None,
                env=dict.fromkeys(_THREAD_VARIABLES, "1"),
            )
            self._client = Client(self._cluster)
            self.address = f"local:{local_workers}"
        else:
            try:
                self._client = Client(address, timeout="10s")
            except (OSError, TimeoutError) as err:
                raise EngineError(
                    f"--cluster {address}: no Dask scheduler answers ({err})"
                ) from None
            self.address = address
        self.workers = len(self._client.scheduler_info(n_workers=-1).get("workers", {})) or 1

    def submit(self, task: TrialTask) -> Any:
        # pure=False: a trial is never deduplicated by Dask; the runner decides what runs.
        return self._client.submit(execute_trial, task, pure=False, key=f"trial-{task.tid}")

    def wait(self, futures: Iterable[Any]) -> set[Any]:
        from distributed import wait

        done, _ = wait(list(futures), return_when="FIRST_COMPLETED")
        return set(done)

    def close(self, *, cancel: bool = False) -> None:
        self._client.close()
        if self._cluster is not None:
            self._cluster.close()

    def describe(self) -> dict[str, Any]:
        return {"engine": self.name, "workers": self.workers, "cluster": self.address}


def parse_cluster(text: str) -> tuple[str | None, int | None]:
    """``"local:N"`` as ``(None, N)``; ``"tcp://HOST:PORT"`` as ``(address, None)``.

    Raises:
        ValueError: any other form (the message lists the two).
    """
    if text.startswith("local:"):
        count = text.removeprefix("local:")
        if count.isdigit() and int(count) >= 1:
            return None, int(count)
        raise ValueError(f"--cluster {text!r}: local:N needs a worker count N >= 1")
    if text.startswith(("tcp://", "tls://")):
        host, _, port = text.split("://", 1)[1].rpartition(":")
        if host and port.isdigit():
            return text, None
    raise ValueError(f"--cluster {text!r}: expected local:N or tcp://HOST:PORT")


def make_engine(*, workers: int = 1, cluster: str | None = None) -> Engine:
    """The engine for ``--workers`` / ``--cluster``: serial for one worker and no cluster."""
    if cluster is not None:
        address, local_workers = parse_cluster(cluster)
        return DaskEngine(address, local_workers=local_workers)
    return SerialEngine() if workers == 1 else ProcessEngine(workers)
