"""``mrta-train`` / ``python scripts/train.py preset=smoke exp_name=NAME [key=value ...]``."""

from __future__ import annotations

import signal
import sys
from contextlib import nullcontext
from pathlib import Path

from mrta.config import (
    ConfigError,
    cli_args,
    held_interrupts,
    sigterm_as_interrupt,
    undone_on_failure,
)


def main(argv: list[str] | None = None) -> int:
    args = cli_args(argv, __doc__)
    if args is None:
        print("presets: configs/train/*.yaml; every key: see the preset files and mrta/train/config.py")
        return 0

    owns_ray = False
    previous = signal.signal(signal.SIGTERM, sigterm_as_interrupt)  # until the trainer installs its own handlers
    try:
        try:
            with held_interrupts():  # torch imports here
                import torch

                from mrta.collectors.ray import WorkerDied, init_ray
                from mrta.train.checkpoint import CheckpointWriteError
                from mrta.train.config import collector_backend, load_train_config
                from mrta.train.logging import check_backend
                from mrta.train.trainer import Trainer, TrainingDiverged, prepare_run_dir

            cfg = load_train_config(args)
            if cfg.device.startswith("cuda"):
                index, count = torch.device(cfg.device).index or 0, torch.cuda.device_count()
                if index >= count:
                    raise ConfigError(f"device={cfg.device}: this torch sees {count} CUDA device(s)")
            check_backend(cfg)
            if collector_backend(cfg.collector) == "ray":
                owns_ray = init_ray(cfg.ray)  # an unreachable cluster is refused before the run directory exists
            existed = (Path(cfg.runs_dir) / cfg.exp_name).exists()
            try:
                run_dir, resume_from = prepare_run_dir(cfg)
            except (FileExistsError, FileNotFoundError):
                raise
            except OSError as e:  # runs_dir is a file, a read-only disk
                raise ConfigError(f"runs_dir={cfg.runs_dir}: cannot create the run directory ({e.strerror or e})") from None
            # a run directory made just now (a new run's, or resume=PATH's into a new exp_name) goes if
            # the trainer cannot be built; one that existed is left as it was
            with undone_on_failure(run_dir, existed=False) if not existed else nullcontext():
                trainer = Trainer(cfg, run_dir, resume_from=resume_from)
        except (ConfigError, FileExistsError, FileNotFoundError) as e:
            print(f"mrta-train: error: {e}", file=sys.stderr)
            return 2
        except KeyboardInterrupt:
            print("mrta-train: interrupted while starting: no iteration ran", file=sys.stderr)
            return 130
        finally:
            signal.signal(signal.SIGTERM, previous)
        try:
            counters = trainer.run()
        except TrainingDiverged as e:
            print(f"mrta-train: stopped: {e}", file=sys.stderr)
            return 3
        except CheckpointWriteError as e:
            print(f"mrta-train: stopped: {e}", file=sys.stderr)
            return 4
        except WorkerDied as e:
            print(f"mrta-train: stopped: {e}; the run's state is saved: continue with exp_name={cfg.exp_name} "
                  "resume=auto", file=sys.stderr)
            return 5
    finally:
        if owns_ray:
            import ray

            ray.shutdown()
    if trainer.stop_requested:
        print(f"stopped by {trainer.stop_requested} at {counters.frames} frames; continue with "
              f"exp_name={cfg.exp_name} resume=auto (run in {run_dir})")
        return 0
    print(f"done: {counters.frames} frames, {counters.iterations} iterations, run in {run_dir}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
