"""Curriculum stage switch latency: ``push_stage`` into running workers vs rebuilding the collector.

A ``MultiSyncCollector`` with ``--workers`` worker processes (the training environment of the
default preset: full scene, ``--envs`` arenas per worker, torch.compile on) collects a few
batches; then, between batches as the trainer does it, (a) the next stage is pushed to every
worker with ``push_stage`` (``collector.map_fn`` on ``env.base_env.set_stage``), ``--repeats``
times, and (b) the collector is shut down and built again with the new stage, until its first
batch arrives (what a rebuild costs training; pytorch/rl#2896 reports 19-27 s).

    python benchmarks/bench_curriculum.py --workers 2 --repeats 5
"""

from __future__ import annotations

import argparse
import statistics
import time

from mrta.collectors import EnvFactory, make_collector, push_stage
from mrta.curriculum import CurriculumScheduler, load_curriculum
from mrta.envs import load_scenario
from mrta.models import ObservationShapes, make_actor_critic
from mrta.train.config import load_train_config


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--envs", type=int, default=32)
    p.add_argument("--repeats", type=int, default=5)
    a = p.parse_args()
    cfg = load_train_config(["curriculum=default"])
    spec = load_scenario(cfg.env.scenario, **cfg.env.overrides)
    sch = CurriculumScheduler(load_curriculum(cfg.curriculum, spec))
    kwargs = [sch.stage_kwargs(i) for i in range(len(sch.curriculum))]
    factory = EnvFactory(cfg.env.scenario, cfg.env.overrides, a.envs, "cpu", True, stage=kwargs[0])
    probe = EnvFactory(cfg.env.scenario, cfg.env.overrides, 1, "cpu", False)()
    model = make_actor_critic(ObservationShapes.from_spec(probe.observation_spec), action_spec=probe.full_action_spec)
    policy = model.get_policy_operator()
    fpb = a.workers * a.envs * 16

    t0 = time.perf_counter()
    collector = make_collector(factory, policy, num_workers=a.workers, frames_per_batch=fpb)
    it = iter(collector)
    next(it)
    first = time.perf_counter() - t0
    batch_times, pushes = [], []
    for r in range(a.repeats):
        t = time.perf_counter()
        next(it)
        batch_times.append(time.perf_counter() - t)
        t = time.perf_counter()
        push_stage(collector, kwargs[1 + r % (len(kwargs) - 1)])
        pushes.append(time.perf_counter() - t)
    t = time.perf_counter()
    next(it)
    batch_times.append(time.perf_counter() - t)
    t = time.perf_counter()
    collector.shutdown()
    collector = make_collector(
        EnvFactory(cfg.env.scenario, cfg.env.overrides, a.envs, "cpu", True, stage=kwargs[2]), policy,
        num_workers=a.workers, frames_per_batch=fpb,
    )
    next(iter(collector))
    rebuild = time.perf_counter() - t
    collector.shutdown()
    print(f"workers={a.workers} envs/worker={a.envs} frames/batch={fpb}")
    print(f"first batch after construction: {first:.2f} s; steady batch: median {statistics.median(batch_times):.3f} s")
    print(f"push_stage: median {1e3 * statistics.median(pushes):.1f} ms over {len(pushes)} switches "
          f"(min {1e3 * min(pushes):.1f}, max {1e3 * max(pushes):.1f})")
    print(f"rebuild (shutdown + construct + first batch): {rebuild:.2f} s "
          f"= {rebuild / statistics.median(pushes):,.0f}x the push")


if __name__ == "__main__":
    main()
