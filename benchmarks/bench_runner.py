"""What one robot's control step costs on the robot: ``mrta.deploy.PolicyRunner.act`` of the
shipped ONNX actor (numpy and onnxruntime, no torch), from a raw 360-beam LDS-01 scan, the
team's poses and the goals, as a TurtleBot3 would call it every 0.1 s.

The inputs are those of robot 0 in full-task simulator episodes (seeds 0, 1, ...; robots
driving random commands, so the scans hold moving obstacles), replayed in order into one runner
per case: the network alone (the layer keys null) and the default (the actor's ``mrta.scenario``:
the four safety layers, the shield on the runner's own scan tracks). Median and 95th percentile
of ``--steps`` calls after a warm-up; ONNX Runtime's default threads unless ``--threads``.

    python benchmarks/bench_runner.py --steps 2000
"""

from __future__ import annotations

import argparse
import math
import statistics
import time
from pathlib import Path

import numpy as np
import torch

from mrta.deploy import LaserScan, PolicyRunner
from mrta.deploy.runner import open_actor, read_scenario, without_layers
from mrta.envs import make_env

ACTOR = Path(__file__).resolve().parents[1] / "pretrained" / "mrta_full_task_actor.onnx"


def recorded_inputs(steps: int) -> list[tuple[LaserScan, np.ndarray, np.ndarray]]:
    """``steps`` control steps of robot 0 in simulator episodes: (LDS-01 scan, poses, goals);
    each episode restarts at a new seed."""
    env = make_env("full", num_envs=1)
    out, seed = [], 0
    while len(out) < steps:
        env.set_seed(seed)
        td = env.reset()
        while len(out) < steps:
            w = env.world
            ranges = w.lidar()[0, 0].numpy()
            raw = np.where(ranges >= env.spec.lidar.range_max - 1e-6, 0.0, ranges)  # LDS-01: 0 is no return
            scan = LaserScan(raw, angle_min=0.0, angle_increment=2 * math.pi / len(raw), range_min=0.12, range_max=3.5)
            poses = torch.cat((w.robot_pos[0], w.robot_yaw[0, :, None]), -1).numpy()
            out.append((scan, poses, w.goal_pos[0].numpy()))
            td = env.step(env.full_action_spec.rand().update(td.exclude("agents")))["next"]
            if td["done"].item():
                break
        seed += 1
    return out


def time_runner(runner: PolicyRunner, inputs, warmup: int) -> tuple[float, float]:
    """Median and 95th percentile (ms) of ``runner.act`` over ``inputs`` (the first ``warmup``
    calls not counted)."""
    times = []
    runner.reset(*inputs[0])
    for k, (scan, poses, goals) in enumerate(inputs[1:]):
        t = time.perf_counter()
        runner.act(scan, poses, goals)
        if k >= warmup:
            times.append(time.perf_counter() - t)
    times.sort()
    return 1e3 * statistics.median(times), 1e3 * times[int(0.95 * (len(times) - 1))]


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--steps", type=int, default=2000)
    p.add_argument("--warmup", type=int, default=100)
    a = p.parse_args()
    inputs = recorded_inputs(a.steps + a.warmup + 1)
    spec = read_scenario(open_actor(ACTOR))
    alone = without_layers(spec)
    print("| runner | act median (ms) | 95th percentile (ms) |")
    print("| --- | ---: | ---: |")
    for name, scenario in (("the network alone", alone), ("the default: four layers, shield on its own scan tracks", spec)):
        med, p95 = time_runner(PolicyRunner(ACTOR, robot=0, scenario=scenario), inputs, a.warmup)
        print(f"| {name} | {med:.3f} | {p95:.3f} |")


if __name__ == "__main__":
    main()
