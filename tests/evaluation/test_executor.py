"""The executors: results by name in job order; a job that raises or kills its worker is rerun, then
reported by name with its traceback, while every finished result is kept; flags in LeRobot's draccus style."""

from __future__ import annotations

import os
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import draccus
import pytest

from lerobot_tear.evaluation.executor import (
    ExecutorConfig,
    Job,
    JobsFailed,
    LocalExecutorConfig,
    RayExecutorConfig,
    start_local_ray,
)


def square(x: int) -> int:
    return x * x


def worker_pid() -> int:
    return os.getpid()


def count_attempt(log: str) -> int:
    """Appends a line to `log`; returns how many attempts it now holds (shared by all worker processes)."""
    with open(log, "a") as file:
        file.write("attempt\n")
    return len(Path(log).read_text().splitlines())


def fails_first_time(log: str) -> str:
    attempt = count_attempt(log)
    if attempt == 1:
        raise RuntimeError("the first attempt fails")
    return f"succeeded on attempt {attempt}"


def always_fails(log: str) -> None:
    count_attempt(log)
    raise ValueError("this condition cannot be evaluated")


def kills_its_worker(log: str) -> None:
    count_attempt(log)
    os._exit(7)


def wait_for(done: Callable[[], bool], what: str) -> None:
    deadline = time.monotonic() + 120.0
    while not done():
        if time.monotonic() > deadline:
            raise TimeoutError(f"gave up waiting for {what}")
        time.sleep(0.01)


def crashes_beside_a_neighbour(folder: str) -> None:
    """Kills its worker once the neighbour job has started, so that both are running on the pool."""
    count_attempt(os.path.join(folder, "crasher_attempts"))
    Path(folder, "crasher.pid").write_text(str(os.getpid()))
    wait_for(Path(folder, "neighbour.started").exists, "the neighbour to start")
    os._exit(7)


def runs_until_the_crasher_is_gone(folder: str) -> str:
    Path(folder, "neighbour.started").touch()
    pid_file = Path(folder, "crasher.pid")
    wait_for(pid_file.exists, "the crasher to start")
    wait_for(lambda: not _alive(int(pid_file.read_text())), "the crasher's worker to die")
    return "finished"


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    return True


def attempts(log: Path) -> int:
    return len(log.read_text().splitlines()) if log.exists() else 0


def test_results_come_back_by_name_in_job_order() -> None:
    jobs = [Job(f"j{k}", square, {"x": x}) for k, x in enumerate((3, 1, 4, 1, 5))]
    results = LocalExecutorConfig(workers=2).run(jobs, progress=False)
    assert list(results) == ["j0", "j1", "j2", "j3", "j4"]
    assert list(results.values()) == [9, 1, 16, 1, 25]


def test_one_worker_runs_the_jobs_in_this_process_and_more_run_in_others() -> None:
    jobs = [Job(f"j{k}", worker_pid) for k in range(2)]
    assert set(LocalExecutorConfig(workers=1).run(jobs, progress=False).values()) == {os.getpid()}
    assert os.getpid() not in LocalExecutorConfig(workers=2).run(jobs, progress=False).values()


@pytest.mark.parametrize("workers", [1, 2])
def test_a_job_that_raises_once_is_rerun(tmp_path: Path, workers: int) -> None:
    log = tmp_path / "attempts"
    jobs = [Job("flaky", fails_first_time, {"log": str(log)}), Job("steady", square, {"x": 2})]
    results = LocalExecutorConfig(workers=workers, retries=1).run(jobs, progress=False)
    assert results == {"flaky": "succeeded on attempt 2", "steady": 4}


@pytest.mark.parametrize("workers", [1, 2])
def test_a_job_that_keeps_raising_is_reported_by_name_with_its_traceback(
    tmp_path: Path, workers: int
) -> None:
    log = tmp_path / "attempts"
    jobs = [
        Job("a", square, {"x": 3}),
        Job("broken", always_fails, {"log": str(log)}),
        Job("b", square, {"x": 4}),
    ]
    with pytest.raises(JobsFailed) as failure:
        LocalExecutorConfig(workers=workers, retries=2).run(jobs, progress=False)
    assert attempts(log) == 3  # the first attempt and two reruns
    assert list(failure.value.failed) == ["broken"]
    assert "in always_fails" in failure.value.failed["broken"]  # the worker's own frame
    assert "ValueError: this condition cannot be evaluated" in failure.value.failed["broken"]
    assert failure.value.completed == {"a": 9, "b": 16}
    assert "broken: ValueError: this condition cannot be evaluated" in str(failure.value)


def test_a_job_that_kills_its_worker_is_reported_and_its_neighbour_is_not_charged(tmp_path: Path) -> None:
    # No reruns allowed: the neighbour that was running beside the crashing job when its worker died (and
    # the pool with it) must still finish, and the jobs queued behind them too.
    folder = {"folder": str(tmp_path)}
    jobs = [
        Job("crasher", crashes_beside_a_neighbour, folder),
        Job("neighbour", runs_until_the_crasher_is_gone, folder),
    ]
    jobs += [Job(f"j{k}", square, {"x": k}) for k in range(3)]
    with pytest.raises(JobsFailed) as failure:
        LocalExecutorConfig(workers=2, retries=0).run(jobs, progress=False)
    assert list(failure.value.failed) == ["crasher"]
    assert "worker process running job 'crasher' died" in failure.value.failed["crasher"]
    assert failure.value.completed == {"neighbour": "finished", "j0": 0, "j1": 1, "j2": 4}
    assert attempts(tmp_path / "crasher_attempts") == 2  # beside the neighbour (culprit unknown), then alone


def test_bad_job_lists_fail_before_anything_runs() -> None:
    with pytest.raises(ValueError, match="two jobs are named 'x'"):
        LocalExecutorConfig(workers=1).run([Job("x", square, {"x": 1}), Job("x", square, {"x": 2})])
    with pytest.raises(TypeError, match="job 'lambda' cannot be sent to a worker process"):
        LocalExecutorConfig(workers=2).run([Job("lambda", lambda: 1)], progress=False)
    with pytest.raises(ValueError, match="non-empty string"):
        Job("", square)
    assert LocalExecutorConfig().run([]) == {}


@dataclass
class Sweep:
    executor: ExecutorConfig = field(default_factory=LocalExecutorConfig)


def test_the_executor_is_chosen_with_draccus_flags() -> None:
    assert draccus.parse(Sweep, args=[]).executor == LocalExecutorConfig(workers=0, retries=1)
    parsed = draccus.parse(
        Sweep, args=["--executor.type=ray", "--executor.address=auto", "--executor.retries=3"]
    )
    assert parsed.executor == RayExecutorConfig(address="auto", retries=3)
    local = draccus.parse(Sweep, args=["--executor.type=local", "--executor.workers=4"]).executor
    assert local == LocalExecutorConfig(workers=4)
    with pytest.raises(ValueError, match="drop --executor.workers or --executor.address"):
        RayExecutorConfig(address="auto", workers=2)
    with pytest.raises(ValueError, match="retries must be a whole number"):
        LocalExecutorConfig(retries=-1)


@pytest.fixture(scope="module")
def local_ray():
    """One real local Ray instance (2 CPUs) for the module: starting Ray costs seconds."""
    import ray

    start_local_ray(cpus=2)
    try:
        yield ray
    finally:
        ray.shutdown()


def test_ray_runs_the_jobs_as_tasks_and_reruns_a_failed_one(local_ray, tmp_path: Path) -> None:
    log = tmp_path / "attempts"
    jobs = [Job(f"j{k}", square, {"x": k}) for k in range(4)] + [
        Job("flaky", fails_first_time, {"log": str(log)})
    ]
    results = RayExecutorConfig().run(jobs, progress=False)
    assert results == {"j0": 0, "j1": 1, "j2": 4, "j3": 9, "flaky": "succeeded on attempt 2"}
    assert local_ray.is_initialized()  # a session the executor did not start is left open


def test_ray_reports_a_raising_job_and_one_that_kills_its_worker_by_name(local_ray, tmp_path: Path) -> None:
    raising, crashing = tmp_path / "raising", tmp_path / "crashing"
    jobs = [
        Job("broken", always_fails, {"log": str(raising)}),
        Job("crasher", kills_its_worker, {"log": str(crashing)}),
        Job("fine", square, {"x": 5}),
    ]
    with pytest.raises(JobsFailed) as failure:
        RayExecutorConfig(retries=1).run(jobs, progress=False)
    assert list(failure.value.failed) == ["broken", "crasher"]
    assert "ValueError: this condition cannot be evaluated" in failure.value.failed["broken"]
    assert "WorkerCrashedError" in failure.value.failed["crasher"]
    assert failure.value.completed == {"fine": 25}
    assert (attempts(raising), attempts(crashing)) == (2, 2)
