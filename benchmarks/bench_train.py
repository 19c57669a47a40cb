"""End-to-end training throughput (collection + GAE + PPO update) in agent-steps/s.

Runs the real Trainer for ``--iterations`` iterations of a preset and reports the median over
iterations after the first two (which pay for torch.compile). Agent-steps are acting robots
per environment step, i.e. what the loss trains on.

    python benchmarks/bench_train.py --preset default --iterations 12 [key=value ...]
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time

from mrta.train.config import load_train_config
from mrta.train.trainer import Trainer, prepare_run_dir


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--preset", default="default")
    p.add_argument("--iterations", type=int, default=12)
    p.add_argument("overrides", nargs="*", help="key=value training overrides")
    a = p.parse_args()
    with tempfile.TemporaryDirectory() as runs:
        cfg = load_train_config([f"preset={a.preset}", "exp_name=bench", f"runs_dir={runs}", "logger.backend=none",
                                 "logger.progress_bar=false", *a.overrides])
        fpb = cfg.collector.frames_per_batch
        cfg = load_train_config([f"preset={a.preset}", "exp_name=bench", f"runs_dir={runs}", "logger.backend=none",
                                 "logger.progress_bar=false", f"collector.total_frames={fpb * a.iterations}",
                                 f"checkpoint.every_frames={fpb * a.iterations}", *a.overrides])
        run_dir, _ = prepare_run_dir(cfg)
        marks: list[tuple[float, int, int]] = []
        trainer = Trainer(cfg, run_dir, callbacks=[lambda tr, data, m: marks.append(
            (time.perf_counter(), int(m["train/agent_steps_in_batch"]), data.numel()))])
        trainer.run()
    rates = [(n / (t1 - t0), f / (t1 - t0)) for (t0, _, _), (t1, n, f) in zip(marks[1:], marks[2:], strict=False)]
    agent = statistics.median(r[0] for r in rates)
    env = statistics.median(r[1] for r in rates)
    print(f"preset={a.preset} {' '.join(a.overrides)}: {agent:,.0f} agent-steps/s, {env:,.0f} env-steps/s "
          f"(median of {len(rates)} iterations, frames_per_batch={fpb})")


if __name__ == "__main__":
    main()
