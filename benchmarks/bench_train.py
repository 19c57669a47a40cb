"""End-to-end training throughput (collection + GAE + PPO update) in agent-steps/s.

Runs the real Trainer for ``--iterations`` iterations of a preset and reports the median over
iterations after the first two (which pay for torch.compile), with the iteration split into
waiting for the batch (collection, or its transfer from workers) and the update. Agent-steps are acting robots
per environment step, i.e. what the loss trains on. The last line is the host's CPU steal over
the iterations (``mrta.host``: above 5%, a busy host's figure).

    python benchmarks/bench_train.py --preset default --iterations 12 [key=value ...]
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time

from trainer_config import bench_config

from mrta.host import describe
from mrta.train.trainer import Trainer, prepare_run_dir


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--preset", default="default")
    p.add_argument("--iterations", type=int, default=12)
    p.add_argument("overrides", nargs="*", help="key=value training overrides")
    a = p.parse_args()
    with tempfile.TemporaryDirectory() as runs:
        fpb = bench_config(runs, f"preset={a.preset}", *a.overrides).collector.frames_per_batch
        cfg = bench_config(runs, f"preset={a.preset}", f"collector.total_frames={fpb * a.iterations}",
                           f"checkpoint.every_frames={fpb * a.iterations}", *a.overrides)
        run_dir, _ = prepare_run_dir(cfg)
        marks: list[tuple[float, int, int, float, float, float | None]] = []
        trainer = Trainer(cfg, run_dir, callbacks=[lambda tr, data, m: marks.append(
            (time.perf_counter(), int(m["train/agent_steps_in_batch"]), data.numel(),
             m["time/collection_s"], m["time/update_s"], m.get("time/cpu_steal")))])
        trainer.run()
    steady = list(zip(marks[1:], marks[2:], strict=False))
    rates = [(n / (t1 - t0), f / (t1 - t0)) for (t0, *_), (t1, n, f, *_) in steady]
    agent = statistics.median(r[0] for r in rates)
    env = statistics.median(r[1] for r in rates)
    seconds = statistics.median(t1 - t0 for (t0, *_), (t1, *_) in steady)
    collect = statistics.median(m[3] for m in marks[2:])
    update = statistics.median(m[4] for m in marks[2:])
    print(f"preset={a.preset} {' '.join(a.overrides)}: {agent:,.0f} agent-steps/s, {env:,.0f} env-steps/s, "
          f"{seconds:.2f} s per iteration (waiting for the batch {collect:.2f} s, update {update:.2f} s) "
          f"(median of {len(rates)} iterations, frames_per_batch={fpb})")
    steals = [m[5] for m in marks[2:] if m[5] is not None]
    print(describe(statistics.median(steals) if steals else None) + " (median per iteration)")


if __name__ == "__main__":
    main()
