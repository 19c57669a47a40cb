"""Memory over a long run: the real Trainer (collection + GAE + PPO updates, checkpoints,
logging) for ``--frames`` environment steps, sampling the process's resident memory (RSS) and
open file descriptors after every iteration.

    python benchmarks/bench_soak.py --frames 10000000 --csv soak.csv [key=value ...]

Prints RSS after the warm-up (the first ``--warmup`` iterations: compilation, allocator
growth), at the end, the least-squares slope over the rest in MB per million steps, and
whether memory is flat: the fitted growth over the whole run below ``--flat-mb``.
"""

from __future__ import annotations

import argparse
import csv
import os
import resource
import tempfile
import time
from dataclasses import dataclass

import numpy as np

from mrta.train.config import load_train_config
from mrta.train.trainer import Trainer, prepare_run_dir


def rss_mb() -> float:
    """Resident set size of this process now (Linux /proc), in MB."""
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024  # peak, where /proc is missing


def open_fds() -> int:
    return len(os.listdir("/proc/self/fd"))


@dataclass
class Soak:
    frames: list[int]
    rss: list[float]
    fds: list[int]
    seconds: float
    warmup: int

    @property
    def slope_mb_per_million(self) -> float:
        f, r = np.array(self.frames[self.warmup:]), np.array(self.rss[self.warmup:])
        return float(np.polyfit(f / 1e6, r, 1)[0]) if len(f) > 2 else float("nan")


def malloc_trim() -> None:
    """Hand the C allocator's free memory back to the OS (glibc ``malloc_trim(0)``), so RSS
    counts what is in use rather than what the allocator keeps for reuse."""
    import ctypes

    ctypes.CDLL("libc.so.6").malloc_trim(0)


def soak(frames: int, overrides: list[str], warmup: int = 5, csv_path: str | None = None, trim: bool = False) -> Soak:
    with tempfile.TemporaryDirectory() as runs:
        base = ["preset=default", "exp_name=soak", f"runs_dir={runs}", "logger.progress_bar=false",
                f"collector.total_frames={frames}", "checkpoint.every_frames=1000000", "checkpoint.keep_last=2"]
        cfg = load_train_config([*base, *overrides])
        run_dir, _ = prepare_run_dir(cfg)
        out = Soak([], [], [], 0.0, warmup)

        def sample(trainer, data, metrics) -> None:
            if trim:
                malloc_trim()
            out.frames.append(trainer.counters.frames)
            out.rss.append(rss_mb())
            out.fds.append(open_fds())

        t0 = time.perf_counter()
        Trainer(cfg, run_dir, callbacks=[sample]).run()
        out.seconds = time.perf_counter() - t0
    if csv_path:
        with open(csv_path, "w", newline="") as f:
            w = csv.writer(f)
            w.writerow(["frames", "rss_mb", "open_fds"])
            w.writerows(zip(out.frames, out.rss, out.fds, strict=True))
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--frames", type=int, default=10_000_000)
    p.add_argument("--warmup", type=int, default=5, help="iterations left out of the slope")
    p.add_argument("--flat-mb", type=float, default=100.0, help="fitted growth over the run that still counts as flat")
    p.add_argument("--csv", default=None, help="write every sample here")
    p.add_argument("--trim", action="store_true", help="malloc_trim(0) before each sample: RSS in use, not kept by the allocator")
    p.add_argument("overrides", nargs="*", help="key=value training overrides")
    a = p.parse_args()
    s = soak(a.frames, a.overrides, a.warmup, a.csv, a.trim)
    growth = s.slope_mb_per_million * (s.frames[-1] - s.frames[a.warmup]) / 1e6
    print(f"{s.frames[-1]:,} env-steps in {s.seconds / 60:.1f} min; RSS after warm-up ({a.warmup} iterations) "
          f"{s.rss[a.warmup]:.0f} MB, at the end {s.rss[-1]:.0f} MB, max {max(s.rss):.0f} MB; slope "
          f"{s.slope_mb_per_million:+.2f} MB per 10^6 steps (fitted growth {growth:+.0f} MB); open fds "
          f"{s.fds[a.warmup]} -> {s.fds[-1]} (max {max(s.fds)}); memory {'flat' if abs(growth) < a.flat_mb else 'NOT flat'}")


if __name__ == "__main__":
    main()
