"""Where evaluation jobs run: in this process, in local worker processes, or on a Ray cluster.

A sweep (policies × conditions × seeds) is a list of named `Job`s; an executor runs them and returns their
results by name, in job order. A job that raises, or whose worker process dies, is rerun up to `retries`
times, then reported by name with its traceback in `JobsFailed`, which keeps every finished result: no job
is silently dropped from an average. The executor is a draccus choice (LeRobot's config style):

    --executor.type=local                        # default: local worker processes, one per core
    --executor.type=local --executor.workers=1   # serially in this process (debugging, profiling)
    --executor.type=ray                          # a new local Ray instance (the `ray` extra)
    --executor.type=ray --executor.address=auto  # join the running cluster (`ray start --head` on the head)
    --executor.type=ray --executor.address=ray://head:10001   # a remote cluster through Ray Client
    --executor.retries=2                         # reruns of a failed job before it is reported
"""

from __future__ import annotations

import abc
import logging
import os
import pickle
import sys
import tempfile
import traceback
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, field
from multiprocessing import get_context
from pathlib import Path
from typing import Any

import draccus
from tqdm import tqdm

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class Job:
    """One unit of work: `fn(**kwargs)`, known by `name` in results and failure reports.

    `fn` must be a module-level function and `kwargs` picklable: worker processes receive them pickled."""

    name: str
    fn: Callable[..., Any]
    kwargs: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if not (isinstance(self.name, str) and self.name):
            raise ValueError(f"a job's name must be a non-empty string, got {self.name!r}")
        if not callable(self.fn):
            raise TypeError(f"job {self.name!r}: fn must be callable, got {self.fn!r}")
        if not isinstance(self.kwargs, Mapping):
            raise TypeError(
                f"job {self.name!r}: kwargs must be a mapping of argument names, got {self.kwargs!r}"
            )

    def __call__(self) -> Any:
        return self.fn(**self.kwargs)


class JobsFailed(RuntimeError):
    """Some jobs failed on every attempt. `.failed`: {name: traceback text of the last attempt};
    `.completed`: {name: result} of the jobs that finished, in job order."""

    def __init__(self, failed: Mapping[str, str], completed: Mapping[str, Any], attempts: int) -> None:
        self.failed = dict(failed)
        self.completed = dict(completed)
        total = len(self.failed) + len(self.completed)
        lines = [
            (
                f"{len(self.failed)} of {total} jobs failed ({attempts} attempt{'s' * (attempts > 1)} each); "
                f"{len(self.completed)} finished and are kept in .completed:"
            )
        ]
        lines += [f"  {name}: {_last_line(text)}" for name, text in self.failed.items()]
        super().__init__("\n".join(lines))


def _last_line(text: str) -> str:
    lines = [line for line in text.strip().splitlines() if line.strip()]
    return lines[-1].strip() if lines else "(no message)"


def _error_text(error: BaseException) -> str:
    """The traceback of `error`, including a worker's remote traceback (its `__cause__`)."""
    return "".join(traceback.format_exception(error))


def _cores() -> int:
    """Cores this process may run on (its CPU affinity where the platform reports it)."""
    if hasattr(os, "sched_getaffinity"):
        return len(os.sched_getaffinity(0))
    return os.cpu_count() or 1


class _Ledger:
    """Results, attempts and failures of one `run`, and its progress bar."""

    def __init__(self, jobs: Sequence[Job], retries: int, bar: tqdm) -> None:
        self.order = [job.name for job in jobs]
        self.retries = retries
        self.bar = bar
        self.results: dict[str, Any] = {}
        self.failed: dict[str, str] = {}
        self.attempts: dict[str, int] = dict.fromkeys(self.order, 0)

    def succeeded(self, job: Job, value: Any) -> None:
        self.results[job.name] = value
        self.bar.update(1)

    def charge(self, job: Job, error_text: str) -> bool:
        """Counts a failed attempt of `job`; True when it should run again."""
        self.attempts[job.name] += 1
        if self.attempts[job.name] <= self.retries:
            logger.warning(
                "job %r failed (attempt %d of %d), running it again: %s",
                job.name,
                self.attempts[job.name],
                self.retries + 1,
                _last_line(error_text),
            )
            return True
        self.failed[job.name] = error_text
        self.bar.update(1)
        self.bar.set_postfix(failed=len(self.failed))
        return False

    def outcome(self) -> dict[str, Any]:
        completed = {name: self.results[name] for name in self.order if name in self.results}
        if self.failed:
            failed = {name: self.failed[name] for name in self.order if name in self.failed}
            raise JobsFailed(failed, completed, attempts=self.retries + 1)
        return completed


@dataclass
class ExecutorConfig(draccus.ChoiceRegistry, abc.ABC):
    """Runs a list of jobs; `--executor.type=local|ray`."""

    # Reruns of a job that raised or whose worker died, before it is reported in JobsFailed.
    retries: int = 1

    def __post_init__(self) -> None:
        if not (isinstance(self.retries, int) and self.retries >= 0):
            raise ValueError(f"executor.retries must be a whole number >= 0, got {self.retries!r}")

    def run(self, jobs: Sequence[Job], *, progress: bool = True, desc: str = "jobs") -> dict[str, Any]:
        """Runs every job; returns {name: result} in job order, or raises `JobsFailed` naming the jobs that
        failed on every attempt (with the results of the others)."""
        jobs = list(jobs)
        _check_names(jobs)
        if not jobs:
            return {}
        with tqdm(total=len(jobs), desc=desc, unit="job", disable=not progress) as bar:
            ledger = _Ledger(jobs, self.retries, bar)
            self._execute(jobs, ledger)
        return ledger.outcome()

    @abc.abstractmethod
    def _execute(self, jobs: list[Job], ledger: _Ledger) -> None:
        """Runs `jobs`, reporting each attempt's outcome to `ledger` and rerunning what it asks."""


def _check_names(jobs: Sequence[Job]) -> None:
    seen: set[str] = set()
    for job in jobs:
        if not isinstance(job, Job):
            raise TypeError(f"executors run Job objects, got {job!r}")
        if job.name in seen:
            raise ValueError(
                f"two jobs are named {job.name!r}: results are reported by name, make them unique"
            )
        seen.add(job.name)


def _check_workers(workers: int, what: str) -> None:
    if not (isinstance(workers, int) and workers >= 0):
        raise ValueError(f"executor.workers must be 0 (one per core) or a number of {what}, got {workers!r}")


def _run_marked(job: Job, marker: str) -> Any:
    """Runs `job` in a pool worker, first leaving `marker` so that the parent knows the job had started
    if the worker dies."""
    Path(marker).touch()
    return job()


@ExecutorConfig.register_subclass("local")
@dataclass
class LocalExecutorConfig(ExecutorConfig):
    """Jobs in worker processes of this machine (spawned: no state shared with this process).

    When a worker dies, its pool is replaced. If several jobs were running on it, each of them is run again
    alone, so that the crash is charged to the job that caused it and not to its neighbours."""

    # Worker processes: 0 = one per core; 1 = serially in this process (a crashing job ends the process).
    workers: int = 0

    def __post_init__(self) -> None:
        super().__post_init__()
        _check_workers(self.workers, "processes")

    @property
    def processes(self) -> int:
        """Worker processes `run` uses (1: none, jobs run in this process)."""
        return self.workers or _cores()

    def _execute(self, jobs: list[Job], ledger: _Ledger) -> None:
        if self.processes == 1:
            self._run_serially(jobs, ledger)
            return
        for job in jobs:
            try:
                pickle.dumps(job)
            except Exception as error:
                raise TypeError(
                    f"job {job.name!r} cannot be sent to a worker process: its fn must be a module-level "
                    f"function and its kwargs picklable ({error})"
                ) from error
        with tempfile.TemporaryDirectory(prefix="lerobot_tear_jobs_") as markers:
            pending, alone = jobs, []
            while pending or alone:
                if alone:
                    rerun, suspects = self._pool_round([alone.pop(0)], 1, ledger, markers)
                    alone += suspects
                    pending = pending + rerun
                else:
                    pending, suspects = self._pool_round(pending, self.processes, ledger, markers)
                    alone += suspects

    def _run_serially(self, jobs: list[Job], ledger: _Ledger) -> None:
        for job in jobs:
            while True:
                try:
                    value = job()
                except Exception as error:
                    if not ledger.charge(job, _error_text(error)):
                        break
                else:
                    ledger.succeeded(job, value)
                    break

    def _pool_round(
        self, jobs: list[Job], processes: int, ledger: _Ledger, markers: str
    ) -> tuple[list[Job], list[Job]]:
        """Runs `jobs` on a fresh pool. Returns (jobs to run again, jobs to run again alone): a job that
        raised goes to the first list; after a worker died, the one job that had started goes to the second
        (charged) — if several had started, all of them (not charged: the culprit is unknown) — and the
        queued jobs that had not started go to the first, not charged."""
        folder = tempfile.mkdtemp(dir=markers)
        again: list[Job] = []
        cut_off: list[tuple[int, Job]] = []  # (index, job) of the jobs a dying worker took down
        pool = ProcessPoolExecutor(max_workers=min(processes, len(jobs)), mp_context=get_context("spawn"))
        try:
            futures = {
                pool.submit(_run_marked, job, os.path.join(folder, str(index))): (index, job)
                for index, job in enumerate(jobs)
            }
            for future in as_completed(futures):
                index, job = futures[future]
                try:
                    value = future.result()
                except BrokenProcessPool:
                    cut_off.append((index, job))
                    continue
                except Exception as error:
                    if ledger.charge(job, _error_text(error)):
                        again.append(job)
                    continue
                ledger.succeeded(job, value)
        except BaseException:
            pool.shutdown(wait=False, cancel_futures=True)
            raise
        pool.shutdown(wait=True)
        cut_off.sort(key=lambda entry: entry[0])
        started = [job for index, job in cut_off if os.path.exists(os.path.join(folder, str(index)))]
        if len(started) > 1:
            queued = [job for index, job in cut_off if not os.path.exists(os.path.join(folder, str(index)))]
            return again + queued, started
        # One job had started: the crash is its own. None had: the worker died starting up (e.g. an import
        # failing in it), so every job it cut off is charged, or they would be rerun forever.
        charged = started or [job for _, job in cut_off]
        queued = [job for _, job in cut_off if all(job is not other for other in charged)]
        crashed = [job for job in charged if ledger.charge(job, _crash_text(job, started=bool(started)))]
        return again + queued, crashed


def _crash_text(job: Job, *, started: bool) -> str:
    if started:
        return f"the worker process running job {job.name!r} died (killed, out of memory or os._exit)"
    return f"the worker process died before job {job.name!r} started (see the worker's output above)"


@ExecutorConfig.register_subclass("ray")
@dataclass
class RayExecutorConfig(ExecutorConfig):
    """Jobs as Ray tasks (one CPU each) on a local Ray instance or a cluster (pip install
    'lerobot_robot_tear[ray]'). A task whose worker dies counts as a failed attempt of its job. Ray is shut
    down at the end only if `run` started it; a session already open in this process is used as it is."""

    # None: start a new local Ray instance; "auto": join the cluster on this machine (`ray start --head`);
    # "ray://host:10001": a remote cluster through Ray Client.
    address: str | None = None
    # CPUs of the local instance when address is None: 0 = one per core.
    workers: int = 0

    def __post_init__(self) -> None:
        super().__post_init__()
        _check_workers(self.workers, "CPUs")
        if self.address is not None and self.workers:
            raise ValueError(
                f"executor.workers sets the CPUs of a local Ray instance; the cluster at {self.address!r} "
                "has its own: drop --executor.workers or --executor.address"
            )

    def _execute(self, jobs: list[Job], ledger: _Ledger) -> None:
        ray = _import_ray()
        started = not ray.is_initialized()
        if started:
            if self.address is None:
                start_local_ray(self.workers)
            else:
                try:
                    ray.init(address=self.address, log_to_driver=False, logging_level=logging.WARNING)
                except ConnectionError as error:
                    raise ConnectionError(
                        f"no Ray cluster answers at --executor.address={self.address}: start one (`ray start "
                        "--head` on its head node) or drop --executor.address to run on a new local instance"
                    ) from error
        try:
            _run_tasks(ray, jobs, ledger)
        finally:
            if started:
                ray.shutdown()


def _import_ray() -> Any:
    try:
        import ray
    except ImportError as error:
        raise ImportError(
            "--executor.type=ray needs Ray: pip install 'lerobot_robot_tear[ray]' (or 'ray>=2.40')"
        ) from error
    return ray


def start_local_ray(cpus: int = 0) -> None:
    """Starts a new local Ray instance with `cpus` CPUs (0: one per core), no dashboard, worker output
    kept in Ray's logs. Its workers import from this process's `sys.path`, as spawned processes do, so a
    job's function is found wherever this process found it."""
    ray = _import_ray()
    ray.init(
        address="local",
        num_cpus=cpus or _cores(),
        include_dashboard=False,
        log_to_driver=False,
        logging_level=logging.WARNING,
        runtime_env={"env_vars": {"PYTHONPATH": os.pathsep.join(path for path in sys.path if path)}},
    )


def _run_job(job: Job) -> Any:
    return job()


def _run_tasks(ray: Any, jobs: list[Job], ledger: _Ledger) -> None:
    """Submits every job as a task (Ray's own retries off: the ledger decides) and collects them."""
    task = ray.remote(max_retries=0, retry_exceptions=False)(_run_job)

    def submit(job: Job) -> Any:
        return task.options(name=job.name).remote(job)

    running = {submit(job): job for job in jobs}
    try:
        while running:
            done, _ = ray.wait(list(running), num_returns=1)
            job = running.pop(done[0])
            try:
                value = ray.get(done[0])
            except Exception as error:
                if ledger.charge(job, _error_text(error)):
                    running[submit(job)] = job
                continue
            ledger.succeeded(job, value)
    finally:
        for ref in running:
            ray.cancel(ref, force=True)
