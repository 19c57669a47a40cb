"""Memory and speed of training on an ``H``-frame observation (the paper preset: 75 frames).

One process, the real Trainer: ``--iterations`` collections + updates, then prints the
tensor bytes of one collected batch, the peak resident memory (RSS) of the process after
building the trainer and at the end, and the
agent-steps per second of the iterations after the first (compilation, allocator growth):

    python benchmarks/bench_history.py preset=paper              # the preset's batch
    python benchmarks/bench_history.py preset=paper env.num_envs=64 collector.frames_per_batch=4096

Run it in a fresh process per measurement (peak RSS is the process's); compare two commits by
running the same command with each on ``PYTHONPATH``.
"""

from __future__ import annotations

import argparse
import json
import resource
import tempfile
import time

import torch
from tensordict import TensorDictBase
from trainer_config import bench_config

from mrta.train.trainer import Trainer, prepare_run_dir


def tensor_bytes(td: TensorDictBase) -> int:
    """Bytes of every distinct tensor storage in ``td`` (a storage shared by entries counts once)."""
    storages = {}
    for leaf in td.values(include_nested=True, leaves_only=True):
        storage = leaf.untyped_storage()
        storages[storage.data_ptr()] = storage.nbytes()
    return sum(storages.values())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--iterations", type=int, default=3, help="collections + updates (the first is warm-up)")
    parser.add_argument("overrides", nargs="*", help="training config key=value (preset=paper ...)")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        cfg = bench_config(tmp, "env.compile=false", *args.overrides)
        tr = Trainer(cfg, prepare_run_dir(cfg)[0])
        setup_rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024  # model, envs, libraries
        batch_bytes, agent_steps, seconds = 0, 0, 0.0
        it = iter(tr.collector)
        for i in range(args.iterations):
            t0 = time.perf_counter()
            data = next(it)
            batch_bytes = max(batch_bytes, tensor_bytes(data))
            metrics = tr.update(data)
            tr.push_weights()
            if i:
                seconds += time.perf_counter() - t0
                agent_steps += int(metrics["train/agent_steps_in_batch"])
            del data
        tr.close()
        tr.lock.release()
    print(json.dumps({
        "overrides": args.overrides,
        "history": tr.shapes.history,
        "threads": torch.get_num_threads(),
        "batch_tensor_MB": round(batch_bytes / 2**20, 1),
        "setup_peak_rss_MB": round(setup_rss, 1),
        "peak_rss_MB": round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, 1),
        "agent_steps_per_s": round(agent_steps / seconds, 1) if seconds else None,
    }))


if __name__ == "__main__":
    main()
