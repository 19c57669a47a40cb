"""Collectors for training, one per ``collector.backend``: ``local`` (a ``Collector`` in this
process), ``multiprocess`` (a ``MultiSyncCollector`` over worker processes on this machine) and
``ray`` (a ``RayCollector`` over actors of a Ray cluster, ``mrta.collectors.ray``).

Workers rebuild the environment from ``EnvFactory``, a picklable description (not a closure).
Worker processes start with ``spawn`` and receive the policy weights through shared memory
(``SharedMemWeightSyncScheme``), Ray actors through the object store; both after every
``update_policy_weights_()``.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field, replace
from typing import Any, Literal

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


BACKENDS = ("local", "multiprocess", "ray")
"""``collector.backend`` values (``auto`` picks ``local`` or ``multiprocess`` from ``num_workers``)."""


def make_collector(
    env_factory: EnvFactory,
    policy,
    *,
    backend: Literal["auto", "local", "multiprocess", "ray"] = "auto",
    num_workers: int = 0,
    frames_per_batch: int,
    device: str = "cpu",
    seed: int = 0,
    threads_per_worker: int = 1,
    ray=None,
):
    """The collector of ``backend``: ``local`` in this process; ``multiprocess`` over
    ``num_workers`` processes (``auto``: one of these two, by ``num_workers``); ``ray`` over the actors ``ray`` (a ``RayConfig``) describes, Ray
    already initialised (``mrta.collectors.ray.init_ray``).

    The collector runs forever: the trainer counts frames, so a resumed run needs no collector
    state. Batches have the batch shape ``[arenas, T]``, or ``[workers, arenas, T]``.
    """
    if backend == "auto":
        backend = "local" if num_workers == 0 else "multiprocess"
    if backend == "local":
        collector = Collector(
            env_factory(), policy, frames_per_batch=frames_per_batch, total_frames=-1, device=device,
            auto_register_policy_transforms=False,  # the policy is feed-forward: no InitTracker needed
        )
    elif backend == "multiprocess":
        from torchrl.weight_update import SharedMemWeightSyncScheme

        worker_factory = replace(env_factory, threads=threads_per_worker)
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
    elif backend == "ray":
        from mrta.collectors.ray import make_ray_collector

        collector = make_ray_collector(env_factory, policy, ray, frames_per_batch=frames_per_batch)
    else:
        raise ValueError(f"backend must be one of {BACKENDS}, got {backend!r}")
    collector.set_seed(seed)
    return collector


def _num_workers(collector) -> int:
    if isinstance(collector, MultiSyncCollector):
        return collector.num_workers
    return getattr(collector, "num_collectors", 1)  # RayCollector: one Collector per actor


def push_stage(collector, stage: dict[str, Any]) -> None:
    """``set_stage(**stage)`` on every environment the collector steps, in worker processes and
    Ray actors too, without rebuilding it: ``map_fn`` runs the call where the environment lives
    (a tensor or object handed to the env factory would only be a copy there). Takes effect at
    each arena's next reset."""
    collector.map_fn("env.base_env.set_stage", list_of_kwargs=[stage] * _num_workers(collector))


def batches(collector, backend: str) -> Iterator:
    """Iterate ``collector`` of ``backend``; on Ray, an actor that died raises
    ``mrta.collectors.ray.WorkerDied`` instead of Ray's own error."""
    if backend != "ray":
        return iter(collector)
    from mrta.collectors.ray import batches as ray_batches

    return ray_batches(collector)
