"""Collectors for training: ``Collector`` in-process, ``MultiSyncCollector`` across workers.

Workers start with ``spawn``: they rebuild the environment from ``EnvFactory``, a picklable
description (not a closure), and receive the policy weights through shared memory
(``SharedMemWeightSyncScheme``) after every ``update_policy_weights_()``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import torch
from torchrl.collectors import Collector, MultiSyncCollector
from torchrl.envs import RewardSum, TransformedEnv

EPISODE_REWARD = ("agents", "episode_reward")


@dataclass(frozen=True)
class EnvFactory:
    """Builds the training environment: the scenario, plus a per-robot episode return."""

    scenario: str
    overrides: dict[str, Any] = field(default_factory=dict)
    num_envs: int = 1
    device: str = "cpu"
    compile: bool = False
    threads: int | None = None
    """torch threads for the process that builds it (set in worker processes)."""
    stage: dict[str, Any] | None = None
    """``MultiRobotEnv.set_stage`` keyword arguments applied before the first reset (curriculum)."""

    def __call__(self) -> TransformedEnv:
        from mrta.envs import make_env

        if self.threads is not None:
            torch.set_num_threads(self.threads)
        overrides = dict(self.overrides)
        overrides["sim"] = {**overrides.get("sim", {}), "compile": self.compile}
        env = make_env(self.scenario, num_envs=self.num_envs, device=self.device, **overrides)
        if self.stage is not None:
            env.set_stage(**self.stage)
        return TransformedEnv(env, RewardSum(in_keys=[("agents", "reward")], out_keys=[EPISODE_REWARD]))


def make_collector(
    env_factory: EnvFactory,
    policy,
    *,
    num_workers: int,
    frames_per_batch: int,
    device: str = "cpu",
    seed: int = 0,
    threads_per_worker: int = 1,
):
    """``num_workers == 0``: a ``Collector`` in this process; else a ``MultiSyncCollector``.

    The collector runs forever (``total_frames=-1``): the trainer counts frames, so a resumed
    run needs no collector state. Batches have the batch shape ``[arenas, T]``.
    """
    if num_workers == 0:
        collector = Collector(
            env_factory(), policy, frames_per_batch=frames_per_batch, total_frames=-1, device=device,
            auto_register_policy_transforms=False,  # the policy is feed-forward: no InitTracker needed
        )
    else:
        from torchrl.weight_update import SharedMemWeightSyncScheme

        worker_factory = EnvFactory(**{**env_factory.__dict__, "threads": threads_per_worker})
        collector = MultiSyncCollector(
            [worker_factory] * num_workers,
            policy,
            frames_per_batch=frames_per_batch,
            total_frames=-1,
            device=device,
            cat_results="stack",
            weight_sync_schemes={"policy": SharedMemWeightSyncScheme(atomic=True)},  # new weights only on update
            auto_register_policy_transforms=False,
        )
    collector.set_seed(seed)
    return collector


def push_stage(collector, stage: dict[str, Any]) -> None:
    """``set_stage(**stage)`` on every environment the collector steps, worker processes included,
    without rebuilding it: ``map_fn`` runs the call inside each worker (a tensor or object handed
    to the env factory would only be a copy there). Takes effect at each arena's next reset."""
    n = getattr(collector, "num_workers", 1) if isinstance(collector, MultiSyncCollector) else 1
    collector.map_fn("env.base_env.set_stage", list_of_kwargs=[stage] * n)
