"""What the layers under the policy cost per environment step, on the full scene.

Each configuration is an environment of its own in this one process, stepped in turn
(``env.step_and_maybe_reset``, random actions from one seed per round, so every configuration
meets the same actions), and the first round is a warm-up (it also pays for torch.compile).
Reports the median env-steps/s over the timed rounds and its ratio to the environment without
layers. Usage:

    python benchmarks/bench_layers.py                  # B=512, 50 steps, 5 timed rounds
    python benchmarks/bench_layers.py --size 64 --repeats 9
"""

from __future__ import annotations

import argparse
import statistics
import time

THREE = {"stop_distance": 0.005, "mover_shield": 1.0, "stall_recovery": 1.5}
CONFIGS = {
    "none": {},
    "monitor 5 mm": {"stop_distance": 0.005},
    "shield 1 s": {"mover_shield": 1.0},
    "stall recovery 1.5 s": {"stall_recovery": 1.5},
    "keep-out 1 cm": {"held_goal_margin": 0.01},
    "the three": THREE,
    "the four": {**THREE, "held_goal_margin": 0.01},
    "shield 1 s on scan tracks": {"mover_shield": 1.0, "mover_shield_tracks": "scan"},
    "the four on scan tracks": {**THREE, "held_goal_margin": 0.01, "mover_shield_tracks": "scan"},
}
"""``robots`` overrides of the ``full`` scenario, by name."""


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--size", type=int, default=512, help="arenas (B)")
    p.add_argument("--steps", type=int, default=50, help="steps per timed round")
    p.add_argument("--repeats", type=int, default=5, help="timed rounds after the warm-up")
    p.add_argument("--threads", type=int, default=2, help="torch threads")
    a = p.parse_args()

    import torch

    from mrta.envs import make_env
    from mrta.host import StealMeter, describe

    torch.set_num_threads(a.threads)
    envs = {}
    for name, robots in CONFIGS.items():
        env = make_env("full", num_envs=a.size, robots=robots)
        env.set_seed(0)
        envs[name] = [env, env.reset()]
    rates: dict[str, list[float]] = {name: [] for name in CONFIGS}
    meter = StealMeter()
    for rnd in range(a.repeats + 1):
        for name, slot in envs.items():
            env, td = slot
            torch.manual_seed(rnd)
            actions = [env.full_action_spec.rand() for _ in range(a.steps)]
            start = time.perf_counter()
            for action in actions:
                td.update(action)
                _, td = env.step_and_maybe_reset(td)
            seconds = time.perf_counter() - start
            slot[1] = td
            if rnd:
                rates[name].append(a.size * a.steps / seconds)
    base = statistics.median(rates["none"])
    print(f"| layers (B={a.size}, {a.threads} threads) | env-steps/s (median of {a.repeats}) | ratio to none |")
    print("| --- | ---: | ---: |")
    for name, r in rates.items():
        print(f"| {name} | {statistics.median(r):,.0f} | {statistics.median(r) / base:.2f} |")
    print(describe(meter.fraction()))


if __name__ == "__main__":
    main()
