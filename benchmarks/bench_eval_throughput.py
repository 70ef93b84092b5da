"""Benchmark of evaluation throughput: lift episodes of the scripted expert per minute per core, one env at a
time against batched envs and against the local executor, in one run on the same seeds.

    python benchmarks/bench_eval_throughput.py        # 32 episodes per mode, a few minutes on a quiet machine
    python benchmarks/bench_eval_throughput.py --episodes=16 --batch-sizes=8 --workers=2

Modes (each runs the episodes of seeds 0..episodes-1 on a cool twin, the expert until success or the
250-tick horizon, and must give the same outcomes):

1. one env at a time: `So101LiftEnv` + `run_expert_episode`, in this process on one core (the baseline);
2. batched: `So101LiftBatch` of n episodes stepped together (`run_expert_batch`), same core;
3. the local executor with `--workers` spawned processes, each job one batch of the first batch size; also
   net of the workers' start-up (spawning and importing, measured with as many idle jobs), which a long
   sweep pays once per worker;
4. `lerobot-tear eval`'s own job (`episodes.run_block`: world (a), cool, the frozen base behind its guarded
   identity rectifier) with one seed per job, against jobs of the first batch size, whose seeds it steps
   together on one `So101LiftBatch`; both must give the same episodes, trajectory hashes included.

Per core: episodes over the CPU time the mode used (this process's, or the workers'); the wall-clock rate
is printed beside it (on a loaded machine wall time measures the neighbours as much as the code).
"""

from __future__ import annotations

import argparse
import os
import resource
import time
from collections.abc import Callable, Sequence

from lerobot_tear.envs.expert import LiftExpert
from lerobot_tear.envs.lift import So101LiftEnv
from lerobot_tear.envs.lift_batch import So101LiftBatch
from lerobot_tear.envs.rollout import EpisodeOutcome, run_expert_batch, run_expert_episode
from lerobot_tear.evaluation.executor import Job, LocalExecutorConfig


def one_at_a_time(seeds: Sequence[int]) -> list[EpisodeOutcome]:
    env, expert = So101LiftEnv(render_mode=None), LiftExpert()
    try:
        return [run_expert_episode(env, expert, seed)[0] for seed in seeds]
    finally:
        env.close()


def batched(seeds: Sequence[int], batch_size: int) -> list[EpisodeOutcome]:
    batch, expert = So101LiftBatch(), LiftExpert()
    outcomes: list[EpisodeOutcome] = []
    for first in range(0, len(seeds), batch_size):
        outcomes += run_expert_batch(batch, seeds[first : first + batch_size], expert)
    batch.close()
    return outcomes


def through_executor(seeds: Sequence[int], batch_size: int, workers: int) -> list[EpisodeOutcome]:
    jobs = [
        Job(f"seeds {first}-{first + batch_size - 1}", batched, {"seeds": seeds[first : first + batch_size],
                                                                   "batch_size": batch_size})
        for first in range(0, len(seeds), batch_size)
    ]  # fmt: skip
    results = LocalExecutorConfig(workers=workers, retries=0).run(jobs, desc="executor")
    return [outcome for outcomes in results.values() for outcome in outcomes]


def eval_jobs(seeds: Sequence[int], block: int) -> list[dict]:
    """The episodes of `lerobot-tear eval` jobs of `block` seeds each (the base in world (a), cool)."""
    from lerobot_tear.evaluation.episodes import run_block

    return [
        episode
        for first in range(0, len(seeds), block)
        for episode in run_block(world="action", condition="cool", method="base", seeds=seeds[first : first + block])
    ]


def idle() -> None:
    """A job that does nothing: what a worker costs before its first episode (spawn, imports)."""


def executor_start_up(workers: int) -> list[EpisodeOutcome]:
    LocalExecutorConfig(workers=workers, retries=0).run(
        [Job(f"idle {k}", idle) for k in range(workers)], progress=False
    )
    return []


def children_cpu_s() -> float:
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def measure(
    run: Callable[[], list[EpisodeOutcome]], *, in_workers: bool
) -> tuple[list[EpisodeOutcome], float, float]:
    """Outcomes, wall seconds and CPU seconds (this process's, or its finished children's) of `run`."""
    cpu = children_cpu_s if in_workers else time.process_time
    wall0, cpu0 = time.perf_counter(), cpu()
    outcomes = run()
    return outcomes, time.perf_counter() - wall0, cpu() - cpu0


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=32)
    parser.add_argument("--batch-sizes", default="8,16", help="comma-separated batch sizes")
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args()
    sizes = [int(size) for size in args.batch_sizes.split(",")]
    seeds = list(range(args.episodes))
    print(f"load average at start: {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")

    cores = os.sched_getaffinity(0)
    os.sched_setaffinity(0, {min(cores)})  # the in-process modes on one core
    runs = {"one env at a time": measure(lambda: one_at_a_time(seeds), in_workers=False)}
    for size in sizes:
        runs[f"batch of {size}"] = measure(lambda size=size: batched(seeds, size), in_workers=False)
    jobs = {f"eval jobs of {block} seed(s)": measure(lambda block=block: eval_jobs(seeds, block), in_workers=False)
            for block in (1, sizes[0])}  # fmt: skip
    os.sched_setaffinity(0, cores)  # the workers inherit the affinity: give them every core again
    executor = f"local executor, {args.workers} workers x batch of {sizes[0]}"
    runs[executor] = measure(lambda: through_executor(seeds, sizes[0], args.workers), in_workers=True)
    _, start_wall, start_cpu = measure(lambda: executor_start_up(args.workers), in_workers=True)
    _, wall, cpu = runs[executor]
    runs[f"{executor}, less the workers' start-up"] = (runs[executor][0], wall - start_wall, cpu - start_cpu)
    print(f"load average at end: {os.getloadavg()[0]:.1f}")
    print(f"workers' start-up ({args.workers} idle jobs): {start_wall:.1f} s wall, {start_cpu:.1f} s CPU")

    reference = runs["one env at a time"][0]
    for name, (outcomes, _, _) in runs.items():
        if outcomes != reference:
            raise SystemExit(f"{name}: outcomes differ from one env at a time")
    episodes = [run[0] for run in jobs.values()]
    if any(other != episodes[0] for other in episodes[1:]):
        raise SystemExit("eval jobs: a batched job's episodes differ from one-seed jobs'")
    if [e["success"] for e in episodes[0]] != [outcome.success for outcome in reference]:
        raise SystemExit("eval jobs: outcomes differ from one env at a time")
    runs |= {name: ([], wall, cpu) for name, (_, wall, cpu) in jobs.items()}
    successes = sum(outcome.success for outcome in reference)
    print(f"\n{args.episodes} episodes per mode, {successes} successes in every mode (identical outcomes)\n")
    base_rate = args.episodes / (runs["one env at a time"][2] / 60)
    print("| mode | wall [s] | CPU [s] | episodes / min / core (CPU) | ratio | episodes / min (wall) |")
    print("|---|---:|---:|---:|---:|---:|")
    for name, (_, wall, cpu) in runs.items():
        rate, per_wall_minute = args.episodes / (cpu / 60), args.episodes / (wall / 60)
        ratio = rate / base_rate
        print(f"| {name} | {wall:.1f} | {cpu:.1f} | {rate:.1f} | {ratio:.2f}x | {per_wall_minute:.1f} |")


if __name__ == "__main__":
    main()
