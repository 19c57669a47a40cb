"""The simulator backends by ``sim.backend`` name, siblings behind one small protocol.

A backend moves a ``World``'s robots and moving obstacles through one control period, casts its
lidar, and follows its state tensors after a reset or a hand edit; spawning, goal claiming and
the episode rules are the world's own, so every backend reads the same scenario, draws the same
episodes from a seed and produces the same keys. ``torch`` (``mrta.envs.torch_backend``): batched
kinematic kernels, for training. ``pymunk`` (``mrta.envs.pymunk_backend``): contact physics, for
checking. Each is imported only when chosen (pymunk is not needed to train); a new backend is a
module with such a class plus an entry here.
"""

from __future__ import annotations

import importlib
from typing import Protocol

import torch
from torch import Tensor

BACKENDS = {"torch": "mrta.envs.torch_backend:TorchBackend", "pymunk": "mrta.envs.pymunk_backend:PymunkBackend"}
"""``sim.backend`` name to ``module:class`` of its backend."""


class Backend(Protocol):
    """What a ``World`` asks of its backend (``__init__(world)``; the world's state tensors are
    the truth that every method reads and writes)."""

    def integrate(self, v: Tensor, omega: Tensor, acting: Tensor) -> tuple[Tensor, Tensor]:
        """One control period with commands ``v``, ``omega`` (``[B, R]``) for the ``acting``
        robots, the world's poses updated; returns ``[B, R]`` still moving, and collided."""
        ...

    def lidar(self, envs: Tensor | None = None) -> Tensor:
        """Noise-free ranges ``[b, R, beams]`` (0 for inactive robots) of all arenas or ``envs``."""
        ...

    def reset(self, idx: Tensor) -> None:
        """The arenas ``idx`` start new episodes (the world has spawned them)."""
        ...

    def sync(self) -> None:
        """The world's tensors were edited by hand: follow them."""
        ...

    def picture(self, env_index: int):
        """The backend's own drawing of arena ``env_index`` as matplotlib axes (pymunk: its
        space, bodies as it simulates them), or None where it has nothing beyond the world's
        state (``MultiRobotEnv.render`` draws that)."""
        ...


def backend_class(name: str, device: torch.device) -> type:
    """The class of backend ``name``; ``ValueError`` if it cannot run on ``device`` (a class
    that sets ``DEVICES`` runs only on those device types)."""
    module, cls = BACKENDS[name].split(":")
    backend = getattr(importlib.import_module(module), cls)
    devices = getattr(backend, "DEVICES", None)
    if devices is not None and device.type not in devices:
        raise ValueError(f"sim.backend={name} runs on the {' or '.join(d.upper() for d in devices)}, got device {device}")
    return backend


def make_backend(world) -> Backend:
    """The backend of ``world.spec.sim.backend`` for ``world``."""
    return backend_class(world.spec.sim.backend, world.device)(world)
