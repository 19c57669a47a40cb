"""Metrics to torchrl's loggers (csv, wandb offline, tensorboard) and a tqdm progress bar."""

from __future__ import annotations

from datetime import datetime
from pathlib import Path

from tqdm import tqdm

from mrta.config import ConfigError
from mrta.train.config import TrainConfig


def check_backend(cfg: TrainConfig) -> None:
    """``ConfigError`` where ``logger.backend`` needs a package this environment lacks (checked
    before a run directory is made; ``make_logger`` would fail at the first iteration)."""
    import importlib.util

    if cfg.logger.backend == "tensorboard" and importlib.util.find_spec("tensorboard") is None:
        raise ConfigError("logger.backend=tensorboard needs the tensorboard package: pip install tensorboard")


def make_logger(cfg: TrainConfig, run_dir: Path):
    """The torchrl logger for ``logger.backend``, writing under ``run_dir``; ``None`` for none."""
    backend = cfg.logger.backend
    if backend == "none":
        return None
    if backend == "csv":
        from torchrl.record.loggers import CSVLogger

        return CSVLogger(exp_name="logs", log_dir=str(run_dir))
    if backend == "tensorboard":
        try:
            from torchrl.record.loggers import TensorboardLogger

            return TensorboardLogger(exp_name="tensorboard", log_dir=str(run_dir))
        except ImportError as e:
            raise ConfigError(f"logger.backend=tensorboard needs the tensorboard package ({e}): pip install tensorboard") from None
    from torchrl.record.loggers import WandbLogger

    return WandbLogger(
        exp_name=cfg.exp_name,
        save_dir=str(run_dir),
        project=cfg.logger.wandb_project,
        offline=cfg.logger.wandb_mode == "offline",
        mode=cfg.logger.wandb_mode,
    )


class MetricLogger:
    """Scalars to the configured backend, a few of them to the progress bar."""

    def __init__(self, cfg: TrainConfig, run_dir: Path) -> None:
        self.cfg, self.run_dir = cfg, run_dir
        self.backend = None
        self.bar: tqdm | None = None

    def start(self, frames: int, total: int) -> None:
        self.backend = make_logger(self.cfg, self.run_dir)
        if self.cfg.logger.progress_bar:
            self.bar = tqdm(total=total, initial=frames, unit="frames", dynamic_ncols=True)
        self._frames = frames

    def log(self, metrics: dict[str, float], frames: int) -> None:
        if self.backend is not None:
            for k, v in metrics.items():
                self.backend.log_scalar(k, float(v), step=frames)
        if self.bar is not None:
            self.bar.update(frames - self._frames)
            post = {"fps": f"{metrics.get('train/fps', 0):.0f}"}
            if "train/success_rate" in metrics:
                post["success"] = f"{metrics['train/success_rate']:.2f}"
            if "curriculum/stage" in metrics:
                post["stage"] = int(metrics["curriculum/stage"])
            self.bar.set_postfix(post)
        self._frames = frames

    def message(self, text: str) -> None:
        """A line for the user (above the progress bar) and, time-stamped, in ``run_dir/events.log``."""
        if self.bar is not None:
            tqdm.write(text)
        else:
            print(text, flush=True)
        with open(self.run_dir / "events.log", "a") as f:
            f.write(f"{datetime.now().isoformat(timespec='seconds')} {text}\n")

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()
        if self.backend is not None and hasattr(self.backend, "experiment") and hasattr(self.backend.experiment, "finish"):
            self.backend.experiment.finish()
