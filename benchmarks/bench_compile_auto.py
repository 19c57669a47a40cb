"""``make_env("full", B)`` with the scenario default ``sim.compile: auto`` against
``compile: false``: env-steps/s with random actions (median of 3 blocks of 20 steps, 1 torch
thread) and the seconds until the first step is done (building, reset, compiling).

    python benchmarks/bench_compile_auto.py 16 32 256
"""

from __future__ import annotations

import statistics
import sys
import time

import torch

from mrta.envs import make_env


def main() -> None:
    torch.set_num_threads(1)
    for B in [int(x) for x in sys.argv[1:] or ["16", "32", "256"]]:
        for sim in ({}, {"compile": False}):
            t0 = time.perf_counter()
            env = make_env("full", num_envs=B, **({"sim": sim} if sim else {}))
            td = env.reset()
            env.step(td.update(env.full_action_spec.rand()))
            first = time.perf_counter() - t0
            rates = []
            for _ in range(3):
                t = time.perf_counter()
                for _ in range(20):
                    td = env.step_and_maybe_reset(td.update(env.full_action_spec.rand()))[1]
                rates.append(20 * B / (time.perf_counter() - t))
            label = "default (auto)" if not sim else "compile=false"
            print(f"B={B} {label}: first step after {first:.1f} s, {statistics.median(rates):,.0f} env-steps/s", flush=True)


if __name__ == "__main__":
    main()
