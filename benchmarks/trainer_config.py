"""The training configuration the trainer benchmarks run: a run directory under ``runs_dir``
named ``bench``, no logger or progress bar, then the benchmark's and the user's overrides."""

from __future__ import annotations

from mrta.train.config import TrainConfig, load_train_config


def bench_config(runs_dir: str, *overrides: str) -> TrainConfig:
    return load_train_config([f"runs_dir={runs_dir}", "exp_name=bench", "logger.backend=none",
                              "logger.progress_bar=false", *overrides])
