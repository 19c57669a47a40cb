"""The simulator backends by ``sim.backend`` name.

``torch`` (``mrta.envs.sim.World``): the batched kinematic world, for training. ``pymunk``
(``mrta.envs.pymunk_world.PymunkWorld``): the same world with contact physics, for checking.
Each is imported only when chosen (pymunk is not needed to train).
"""

from __future__ import annotations

import importlib

import torch

from mrta.envs.scenario import ScenarioSpec

BACKENDS = {"torch": "mrta.envs.sim:World", "pymunk": "mrta.envs.pymunk_world:PymunkWorld"}
"""``sim.backend`` name to ``module:class`` of its world."""


def make_world(spec: ScenarioSpec, num_envs: int, device: torch.device | str = "cpu"):
    """The world of ``spec.sim.backend`` with ``num_envs`` arenas on ``device``."""
    module, cls = BACKENDS[spec.sim.backend].split(":")
    return getattr(importlib.import_module(module), cls)(spec, num_envs, device)
