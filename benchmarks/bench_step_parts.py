"""Where the time of one ``env.rollout`` step goes: the simulator's parts, timed in place.

Runs ``env.rollout(T)`` with random actions on the full scene (as ``../shared/anchors/vs_vmas.py``
does) with a timer around the environment's own stages, and prints each stage's milliseconds
per rollout step (inclusive: a part's children are inside it) and its share of the wall clock.
``rest`` is what lies outside ``_step`` and ``_reset``: TorchRL's step and reset bookkeeping,
the random actions and stacking the steps into the returned TensorDict; ``stacking`` is the
rollout's time minus the same rollout written into a kept TensorDict (``out=``). Each timed
call adds one Python call around it (a few dozen per step). Usage:

    python benchmarks/bench_step_parts.py                  # B = 512, 100 steps, 2 threads
    python benchmarks/bench_step_parts.py --size 256 --steps 50 --threads 1
"""

from __future__ import annotations

import argparse
import statistics
import time
from collections import defaultdict


class PartTimer:
    """Accumulates wall time per call path (``"_step/world.lidar"``) of the wrapped callables."""

    def __init__(self) -> None:
        self.total: dict[str, float] = defaultdict(float)
        self.calls: dict[str, int] = defaultdict(int)
        self._path: list[str] = []

    def wrap(self, owner, name: str, label: str) -> None:
        """Replace ``owner.name`` (an instance's method, a module's function, or a class's
        ``__call__``, which Python looks up on the type) by a timed call."""
        fn = getattr(owner, name)

        def timed(*args, **kwargs):
            self._path.append(label)
            key = "/".join(self._path)
            t = time.perf_counter()
            try:
                return fn(*args, **kwargs)
            finally:
                self.total[key] += time.perf_counter() - t
                self.calls[key] += 1
                self._path.pop()

        setattr(owner, name, timed)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--size", type=int, default=512, help="arenas B")
    p.add_argument("--steps", type=int, default=100, help="rollout length T")
    p.add_argument("--repeats", type=int, default=3, help="timed rollouts (the median is reported)")
    p.add_argument("--threads", type=int, default=2, help="torch threads")
    p.add_argument("--no-compile", action="store_true", help="eager kernels instead of torch.compile")
    a = p.parse_args()

    import torch

    from mrta.envs import make_env, rules
    from mrta.host import StealMeter, describe

    torch.set_num_threads(a.threads)
    env = make_env("full", num_envs=a.size, sim={"compile": not a.no_compile})
    env.set_seed(0)
    w = env.world
    timer = PartTimer()
    for owner, name, label in (
        (env, "_step", "_step"), (env, "_reset", "_reset"),
        (w, "lidar", "world.lidar"), (w.backend, "integrate", "backend.integrate"),
        (w, "_contact_causes", "contact_causes"), (rules, "claim_goals", "rules.claim_goals"),
        (rules, "episode_end", "rules.episode_end"), (env.observer, "step", "observer.step"),
        (env.observer, "polar", "observer.polar"), (type(env.rewards), "__call__", "rewards"),
        (env, "_observation", "_observation"), (w.spawner, "layout", "spawner.layout"),
        (w.spawner, "episode", "spawner.episode"), (env, "_restart_observation", "restart_observation"),
    ):
        timer.wrap(owner, name, label)

    env.rollout(a.steps, break_when_any_done=False)  # warm-up: compilation, allocator
    out = env.rollout(a.steps, break_when_any_done=False)
    walls, reused, parts, resets = [], [], [], []
    meter = StealMeter()
    for _ in range(a.repeats):
        timer.total.clear()
        timer.calls.clear()
        t = time.perf_counter()
        td = env.rollout(a.steps, break_when_any_done=False)
        walls.append(time.perf_counter() - t)
        parts.append(dict(timer.total))
        resets.append((timer.calls["_reset"], int(td["next", "done"].sum())))
        t = time.perf_counter()
        env.rollout(a.steps, break_when_any_done=False, out=out)
        reused.append(time.perf_counter() - t)
    steal = meter.fraction()
    k = walls.index(statistics.median(walls))
    wall, total = walls[k], parts[k]
    per_step = lambda s: 1e3 * s / a.steps  # noqa: E731
    print(f"B = {a.size}, {a.steps} steps, {a.threads} threads: {a.size * a.steps / wall:,.0f} env-steps/s, "
          f"{per_step(wall):.2f} ms per step (median of {a.repeats}); {resets[k][1]} episodes ended, "
          f"{resets[k][0]} calls of _reset")
    print("| part | ms per step | share |")
    print("| --- | ---: | ---: |")

    def rows(parent: str, depth: int) -> None:  # each part, then its children, the costliest first
        children = [k for k in total if k.rpartition("/")[0] == parent]
        for key in sorted(children, key=total.get, reverse=True):
            print(f"| {'. ' * depth}{key.rsplit('/', 1)[-1]} | {per_step(total[key]):.2f} | {total[key] / wall:.0%} |")
            rows(key, depth + 1)

    rows("", 0)
    rest = wall - total.get("_step", 0.0) - total.get("_reset", 0.0)
    print(f"| rest (TorchRL bookkeeping, random actions, stacking) | {per_step(rest):.2f} | {rest / wall:.0%} |")
    stack = wall - statistics.median(reused)
    print(f"| . stacking (rollout minus the same into a kept TensorDict) | {per_step(stack):.2f} | {stack / wall:.0%} |")
    print(describe(steal))


if __name__ == "__main__":
    main()
