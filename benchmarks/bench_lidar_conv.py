"""The lidar convolutions' two CPU paths side by side in one process: ``LidarConv1d``'s
channels-last 2-D convolution against ``nn.Conv1d``'s own, alternating on the same work.

Times the real Trainer's PPO update on one collected batch (the same batch and starting weights
for every run) and the policy's forward pass on that batch's observations without gradients
(what collection runs; with single-frame observations only), each ``--repeats`` times per path,
alternating. One process, because on a 2-core VM fresh processes differ by more than the paths
do (benchmarks/RESULTS.md).

    python benchmarks/bench_lidar_conv.py --preset default --repeats 8 [key=value ...]
"""

from __future__ import annotations

import argparse
import copy
import statistics
import tempfile
import time

import torch
from trainer_config import bench_config

from mrta.host import StealMeter, describe
from mrta.models.policy import LidarConv1d
from mrta.train.trainer import Trainer, prepare_run_dir


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--preset", default="default")
    p.add_argument("--repeats", type=int, default=8)
    p.add_argument("overrides", nargs="*", help="key=value training overrides")
    a = p.parse_args()
    with tempfile.TemporaryDirectory() as runs:
        cfg = bench_config(runs, f"preset={a.preset}", "eval.every_frames=0", *a.overrides)
        trainer = Trainer(cfg, prepare_run_dir(cfg)[0])
        convs = [m for m in trainer.model.modules() if isinstance(m, LidarConv1d)]
        with trainer.streams:
            batch = next(iter(trainer.collector))
            trainer.close()
            start = copy.deepcopy((trainer.model.state_dict(), trainer.optim.state_dict(), trainer.frames))
            times: dict[tuple[str, bool], list[float]] = {}
            for i in range(-2, 2 * a.repeats):  # the first two (one per path) warm up, untimed
                channels_last = i % 4 in (0, 3)  # ABBA order
                for m in convs:
                    m.channels_last = channels_last
                trainer.model.load_state_dict(start[0])
                trainer.optim.load_state_dict(start[1])
                trainer.frames = copy.deepcopy(start[2])  # H-frame stacks: the batch follows the same tail
                t = time.perf_counter()
                trainer.update(batch.clone())
                update_s = time.perf_counter() - t
                forward_s = None
                if trainer.frames is None:
                    with torch.no_grad():
                        t = time.perf_counter()
                        trainer.model(batch.clone())
                        forward_s = time.perf_counter() - t
                if i < 0:
                    meter = StealMeter()  # steal over the timed runs only
                    continue
                times.setdefault(("update", channels_last), []).append(update_s)
                if forward_s is not None:
                    times.setdefault(("forward", channels_last), []).append(forward_s)
            steal = meter.fraction()
    print(f"preset={a.preset} {' '.join(a.overrides)}: {len(convs)} lidar convolutions, "
          f"{batch.numel():,} env-steps per batch, median of {a.repeats} runs per path, alternating")
    print("| pass | nn.Conv1d (s) | channels-last (s) | ratio |")
    print("| --- | ---: | ---: | ---: |")
    for part in ("update", "forward")[: 1 if trainer.frames is not None else 2]:
        before, after = statistics.median(times[part, False]), statistics.median(times[part, True])
        print(f"| {part} | {before:.3f} | {after:.3f} | {before / after:.2f}x |")
    print(describe(steal))


if __name__ == "__main__":
    main()
