"""Checkpoints that survive a kill at any moment and load without unpickling code.

Writes go to a temporary file in the same directory, are flushed and fsynced, then renamed
over the target (``os.replace`` is atomic on POSIX): a reader sees the old file or the new one,
never half of one. Loading uses ``torch.load(weights_only=True)``, which accepts tensors and
plain containers only. ``load_model`` and ``load_policy`` rebuild the network a checkpoint
holds from its stored configuration.
"""

from __future__ import annotations

import os
import pickle
import re
import tempfile
import warnings
from pathlib import Path
from typing import Any

import torch

from mrta.config import ConfigError, build, first_line

_PERIODIC = re.compile(r"^ckpt_(\d{12})\.pt$")


def atomic_save(obj: Any, path: str | Path) -> Path:
    """``torch.save(obj, path)`` through a temporary file and a rename."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            torch.save(obj, f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


class CheckpointError(ConfigError):
    """A checkpoint file that cannot be used: missing, unreadable, not an mrta checkpoint,
    holding code, or of a different network. One line naming the file."""


REQUIRED = ("model", "config", "observation_shapes", "counters")
"""Entries every checkpoint ``Trainer.state`` writes has."""


def load(path: str | Path, required: tuple[str, ...] = REQUIRED) -> dict[str, Any]:
    """A checkpoint written by ``CheckpointManager``, tensors on the CPU; ``CheckpointError``
    for anything else (a truncated or foreign file, random bytes, a pickle that would run code:
    ``weights_only=True`` refuses it before anything runs)."""
    path = Path(path)
    if path.is_dir():
        raise CheckpointError(f"checkpoint {path}: is a directory, not a checkpoint file")
    if not path.is_file():
        raise CheckpointError(f"checkpoint {path}: no such file")
    try:
        with warnings.catch_warnings():  # a foreign pickle's protocol warning would only add noise to the error
            warnings.simplefilter("ignore", UserWarning)
            state = torch.load(path, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as e:
        lines = [ln.strip() for ln in str(e).splitlines() if ln.strip()]
        why = next((ln for ln in lines if ln.startswith(("Unsupported global", "Unsupported operand", "Trying to"))), lines[-1])
        if "GLOBAL" in why or why.startswith("Unsupported global"):
            raise CheckpointError(f"checkpoint {path}: refused: it holds Python objects beyond tensors and plain "
                                  f"containers, which loading would have to run ({why[:120]})") from None
        raise CheckpointError(f"checkpoint {path}: not a torch checkpoint (the weights-only unpickler stopped: "
                              f"{why[:120]})") from None
    except (RuntimeError, EOFError, OSError, ValueError) as e:
        first = first_line(e)
        raise CheckpointError(f"checkpoint {path}: unreadable, truncated or not a torch checkpoint ({first})") from None
    missing = [k for k in required if not isinstance(state, dict) or k not in state]
    if not isinstance(state, dict):
        raise CheckpointError(f"checkpoint {path}: not an mrta training checkpoint (a {type(state).__name__})")
    if missing:
        raise CheckpointError(f"checkpoint {path}: not an mrta training checkpoint (no {missing[0]!r} entry)")
    return state


def restore(module: torch.nn.Module, weights: dict[str, Any], path: str | Path) -> None:
    """``module.load_state_dict(weights)``, or ``CheckpointError`` naming the first parameter
    that differs when the checkpoint holds another network (model preset or observation size)."""
    try:
        module.load_state_dict(weights)
    except RuntimeError as e:
        lines = [ln.strip() for ln in str(e).splitlines() if ln.strip()]
        detail = lines[1] if len(lines) > 1 else lines[0]
        raise CheckpointError(f"checkpoint {path}: its network does not match this configuration "
                              f"(another model.preset or observation size?): {detail[:300]}") from None


def load_model(checkpoint: str | Path):
    """The actor-critic (in eval mode), training config and observation shapes stored in a
    checkpoint; ``CheckpointError`` for a file that is not one."""
    # imported here: saving, loading and locking files need neither torchrl nor the model
    from mrta.models import ObservationShapes, make_actor_critic
    from mrta.train.config import TrainConfig

    state = load(checkpoint)
    try:
        cfg = build(TrainConfig, state["config"])
        shapes = ObservationShapes(**state["observation_shapes"])
    except (ConfigError, TypeError) as e:
        raise CheckpointError(f"checkpoint {checkpoint}: its stored configuration is not valid here ({e})") from None
    model = make_actor_critic(shapes, preset=cfg.model.preset, memory=cfg.model.memory, critic=cfg.model.critic,
                              goals=cfg.model.goals)
    restore(model, state["model"], checkpoint)
    return model.eval(), cfg, shapes


def load_policy(checkpoint: str | Path):
    """The policy operator, training config and observation shapes stored in a checkpoint."""
    model, cfg, shapes = load_model(checkpoint)
    return model.get_policy_operator(), cfg, shapes


class CheckpointManager:
    """Periodic checkpoints ``ckpt_<frames>.pt`` (the last ``keep_last``), ``last.pt`` and ``best.pt``."""

    def __init__(self, directory: str | Path, keep_last: int) -> None:
        self.dir = Path(directory)
        self.keep_last = keep_last

    def periodic(self) -> list[Path]:
        """Periodic checkpoints, oldest first."""
        if not self.dir.is_dir():
            return []
        found = [(int(m.group(1)), p) for p in self.dir.iterdir() if (m := _PERIODIC.match(p.name))]
        return [p for _, p in sorted(found)]

    def latest(self) -> Path | None:
        """The checkpoint a resume should continue from: ``last.pt``, else the newest periodic one."""
        last = self.dir / "last.pt"
        if last.is_file():
            return last
        periodic = self.periodic()
        return periodic[-1] if periodic else None

    def save(self, state: dict[str, Any], frames: int, *, periodic: bool, best: bool) -> None:
        """``last.pt``, and the periodic and best checkpoints when asked; ``CheckpointWriteError``
        when the disk refuses a write (full, read-only), with every earlier file intact."""
        targets = ["last.pt", *([f"ckpt_{frames:012d}.pt"] if periodic else []), *(["best.pt"] if best else [])]
        for name in targets:
            try:
                atomic_save(state, self.dir / name)
            except OSError as e:
                raise CheckpointWriteError(
                    f"could not write checkpoint {self.dir / name} ({e.strerror or e}); the checkpoints already "
                    f"in {self.dir} are intact") from None
        if periodic:
            for old in self.periodic()[: -self.keep_last]:
                old.unlink(missing_ok=True)


class CheckpointWriteError(OSError):
    """Writing a checkpoint failed (disk full, read-only file system); nothing was replaced."""


class RunLock:
    """An exclusive ``flock`` on ``<run_dir>/.lock`` for as long as this process runs the
    directory: a second training process on it is refused. The kernel drops the lock when its
    process ends, however it ends (SIGKILL included), so a dead run never leaves it stuck; the
    file keeps the holder's pid for the message."""

    def __init__(self, run_dir: str | Path) -> None:
        import fcntl

        self.path = Path(run_dir) / ".lock"
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.fd: int | None = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(self.fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.read(self.fd, 64).decode(errors="replace").strip() or "?"
            os.close(self.fd)
            self.fd = None
            raise FileExistsError(f"run directory {self.path.parent} is in use by another training process "
                                  f"(pid {holder}): wait for it to end or stop it, or choose another exp_name") from None
        os.ftruncate(self.fd, 0)
        os.write(self.fd, f"{os.getpid()}\n".encode())

    def release(self) -> None:
        if self.fd is not None:
            os.close(self.fd)  # closing the descriptor releases the flock
            self.fd = None
