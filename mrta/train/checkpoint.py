"""Checkpoints that survive a kill at any moment and load without unpickling code.

Writes go to a temporary file in the same directory, are flushed and fsynced, then renamed
over the target (``os.replace`` is atomic on POSIX): a reader sees the old file or the new one,
never half of one. Loading uses ``torch.load(weights_only=True)``, which accepts tensors and
plain containers only.
"""

from __future__ import annotations

import os
import re
import tempfile
from pathlib import Path
from typing import Any

import torch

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


def load(path: str | Path) -> dict[str, Any]:
    """A checkpoint written by ``CheckpointManager``, tensors on the CPU."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"checkpoint {path} does not exist")
    return torch.load(path, map_location="cpu", weights_only=True)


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
        atomic_save(state, self.dir / "last.pt")
        if periodic:
            atomic_save(state, self.dir / f"ckpt_{frames:012d}.pt")
            for old in self.periodic()[: -self.keep_last]:
                old.unlink(missing_ok=True)
        if best:
            atomic_save(state, self.dir / "best.pt")
