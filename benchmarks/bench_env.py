"""Simulator throughput: env-steps/s and agent-steps/s on the full paper scene.

Modes, each at several batch sizes B:
  raw        World.step + lidar only (no observation, reward or TensorDict)
  step       env.step_and_maybe_reset in a loop (what a collector does)
  rollout    env.rollout(T) with random actions (stacks every step's TensorDict into new memory)
  reused     the same rollout written into one TensorDict kept between calls (``out=``), as a
             collector writes its preallocated batch: what stacking costs beyond the copy
  collector  torchrl MultiSyncCollector, 2 worker processes, random policy

Each (mode, B, scenario) runs in a fresh subprocess so its peak RSS is its own; the number
reported is the median of ``--repeats`` timed runs after a warm-up (which also pays for
torch.compile); the last column is the host's CPU steal over those runs (``mrta.host``: above
5%, a busy host's figure). Usage:

    python benchmarks/bench_env.py                      # the table in benchmarks/RESULTS.md
    python benchmarks/bench_env.py --modes rollout --sizes 256 --scenario paper
    python benchmarks/bench_env.py --modes step --sizes 1 8 32 --backend pymunk --steps 20
"""

from __future__ import annotations

import argparse
import json
import resource
import statistics
import subprocess
import sys
import time
from functools import partial


def _make(scenario: str, num_envs: int, compile_: bool, backend: str = "torch"):
    from mrta.envs import make_env

    env = make_env(scenario, num_envs=num_envs, sim={"compile": compile_, "backend": backend})
    env.set_seed(0)
    return env


def _time(fn, repeats: int) -> tuple[float, float | None]:
    """The median seconds of ``repeats`` timed calls after a warm-up, and the host's CPU steal
    over them (``mrta.host``)."""
    from mrta.host import StealMeter

    fn()  # warm-up (compilation, allocator)
    times = []
    meter = StealMeter()
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return statistics.median(times), meter.fraction()


def run_one(
    mode: str, num_envs: int, scenario: str, steps: int, repeats: int, compile_: bool, threads: int, backend: str
) -> dict:
    import torch

    torch.set_num_threads(threads)
    env = _make(scenario, num_envs, compile_, backend)
    robots = env.spec.robots.count
    td = env.reset()

    if mode == "raw":
        w = env.world
        v = torch.full((num_envs, env.R), 0.1)
        om = torch.full((num_envs, env.R), 0.5)

        def fn():
            for _ in range(steps):
                w.step(v, om)
                w.lidar()
                w.reset(w.time >= w.t_max)  # keep episodes going

    elif mode == "step":
        state = {"td": td}

        def fn():
            for _ in range(steps):
                _, state["td"] = env.step_and_maybe_reset(env.full_action_spec.rand().update(state["td"]))

    elif mode == "rollout":

        def fn():
            env.rollout(steps, break_when_any_done=False)

    elif mode == "reused":
        out = env.rollout(steps, break_when_any_done=False)

        def fn():
            env.rollout(steps, break_when_any_done=False, out=out)

    elif mode == "collector":
        from torchrl.collectors import MultiSyncCollector

        env.close()
        frames = 2 * num_envs * steps
        collector = MultiSyncCollector(
            [partial(_make, scenario, num_envs, compile_, backend)] * 2,
            policy=None,
            frames_per_batch=frames,
            total_frames=-1,
            cat_results="stack",
        )
        it = iter(collector)
        next(it)  # workers start and compile

        def fn():
            next(it)

        dt, steal = _time(fn, repeats)
        collector.shutdown()
        steps_total = 2 * steps
        return _result(mode, num_envs, scenario, robots, steps_total * num_envs / dt, compile_, threads, steal)
    else:
        raise ValueError(f"unknown mode {mode!r}")

    dt, steal = _time(fn, repeats)
    return _result(mode, num_envs, scenario, robots, steps * num_envs / dt, compile_, threads, steal)


def _result(mode, num_envs, scenario, robots, env_steps, compile_, threads, steal):
    peak_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    child_mb = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024
    return {
        "mode": mode,
        "B": num_envs,
        "scenario": scenario,
        "compile": compile_,
        "threads": threads,
        "env_steps_per_s": round(env_steps),
        "agent_steps_per_s": round(env_steps * robots),
        "peak_rss_mb": round(max(peak_mb, child_mb)),
        "cpu_steal": steal,
    }


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--modes", nargs="+", default=["raw", "step", "rollout", "reused", "collector"])
    p.add_argument("--sizes", nargs="+", type=int, default=[1, 32, 256, 1024])
    p.add_argument("--scenario", default="full")
    p.add_argument("--steps", type=int, default=50, help="steps per timed run (rollout length)")
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--threads", type=int, default=2, help="torch threads per process")
    p.add_argument("--no-compile", action="store_true", help="eager lidar instead of torch.compile")
    p.add_argument("--backend", choices=["torch", "pymunk"], default="torch", help="sim.backend")
    p.add_argument("--one", action="store_true", help=argparse.SUPPRESS)
    a = p.parse_args()
    if a.one:
        print(json.dumps(
            run_one(a.modes[0], a.sizes[0], a.scenario, a.steps, a.repeats, not a.no_compile, a.threads, a.backend)
        ))
        return
    print("| mode | B | env-steps/s | agent-steps/s | peak RSS (MB) | host CPU steal |")
    print("| --- | ---: | ---: | ---: | ---: | ---: |")
    for mode in a.modes:
        for b in a.sizes:
            cmd = [sys.executable, __file__, "--one", "--modes", mode, "--sizes", str(b), "--scenario", a.scenario,
                   "--steps", str(a.steps), "--repeats", str(a.repeats), "--threads", str(a.threads),
                   "--backend", a.backend]
            if a.no_compile:
                cmd.append("--no-compile")
            out = subprocess.run(cmd, capture_output=True, text=True)
            if out.returncode != 0:
                print(f"| {mode} | {b} | failed: {out.stderr.strip().splitlines()[-1]} | | | |", flush=True)
                continue
            r = json.loads(out.stdout.strip().splitlines()[-1])
            steal = "-" if r["cpu_steal"] is None else f"{100 * r['cpu_steal']:.1f}%"
            print(f"| {mode} | {b} | {r['env_steps_per_s']:,} | {r['agent_steps_per_s']:,} | {r['peak_rss_mb']:,} | {steal} |",
                  flush=True)


if __name__ == "__main__":
    main()
