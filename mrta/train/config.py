"""Training configuration: YAML presets under ``configs/train/`` plus ``key=value`` overrides.

``load_train_config(["preset=smoke", "exp_name=x", "ppo.lr=3e-4"])`` reads the preset, applies
the overrides (values parsed as YAML scalars, so ``3e-4``, ``true`` and ``[64, 64]`` work),
and validates everything, the scenario included, before anything is created on disk: a bad
key or value raises ``ConfigError`` naming it.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import yaml

from mrta.collectors.ray import RayConfig
from mrta.collectors.ray import check as check_ray
from mrta.config import (
    ConfigError,
    Seed,
    build,
    coerce,
    load_yaml,
    merge,
    nest,
    parse_overrides,
    to_dict,
)

TRAIN_DIR = Path(__file__).resolve().parents[2] / "configs" / "train"


@dataclass(frozen=True)
class EnvConfig:
    scenario: str = "full"
    """Scenario name under configs/scenarios/ or a YAML path."""
    overrides: dict[str, Any] = field(default_factory=lambda: {
        "robots": {"max_reverse_speed": 0.0},
        "observation": {"lidar_bins": 90},
        "reward": {"terms": {"assigned_progress": {"weight": 1.0}, "obstacle": {"weight": 0.2, "clip_max": 0.0},
                             "time": {"weight": 0.1}}},
    })
    """Scenario overrides, e.g. {robots: {count: 1}} or env.overrides.robots.count=1. By default
    the linear action bins drive forward only (0 to 0.26 m/s; docs/paper-deviations.md), the lidar is min-pooled to 90 bins (a smaller encoder input: faster to train than 360) and the motion reward is
    potential-based progress (towards the goal the team's minimum-distance matching assigns,
    ``assigned_progress``) plus obstacle and time penalties: the paper's eq. 4-6 pay a
    positive reward every step, so hovering near a goal beats reaching it (the paper preset
    keeps them)."""
    deploy: dict[str, Any] = field(default_factory=lambda: {
        "robots": {"stop_distance": 0.005, "mover_shield": 1.0, "mover_shield_tracks": "scan",
                   "stall_recovery": 1.5, "held_goal_margin": 0.01},
    })
    """Scenario overrides for wherever the trained policy runs outside training: scripts/eval.py
    (``deploy=false``: without them), the ONNX actor's scenario (scripts/export.py) and so
    ``mrta.deploy.PolicyRunner`` and replay_bag; training and its validation never apply them. A
    key ``overrides`` also sets keeps the training value. By default the four safety layers under
    the policy (mrta/envs/layers.py), each reading only what a robot has: a stall recovery, a
    keep-out around goals others hold, a mover shield on the robot's own tracks from its scans, a
    5 mm collision monitor (docs/paper-deviations.md). ``env.deploy={}``: none. A checkpoint saved
    before this key existed takes this default."""
    num_envs: int = 512
    """Arenas per environment (per collector worker)."""
    compile: bool = True
    """torch.compile the simulator kernels (a few seconds once per process)."""


@dataclass(frozen=True)
class CollectorConfig:
    backend: Literal["auto", "local", "multiprocess", "ray"] = "auto"
    """local: collect in the training process (Collector); multiprocess: num_workers processes on
    this machine (MultiSyncCollector); ray: the actors of the ``ray`` section (RayCollector);
    auto: local if num_workers is 0, else multiprocess."""
    num_workers: int = 0
    """Worker processes of the multiprocess backend (0 with local and ray)."""
    frames_per_batch: int = 16384
    """Environment steps per batch, all workers together (each env step holds every robot)."""
    total_frames: int = 10_000_000
    """Environment steps to train for."""
    threads_per_worker: int = 1
    """torch threads in each worker process."""


@dataclass(frozen=True)
class ModelCfg:
    preset: Literal["default", "paper"] = "default"
    """Network size preset (mrta.models.PRESETS)."""
    precision: Literal["float32", "bfloat16", "auto"] = "auto"
    """Compute dtype of the encoder and trunk (weights stay float32); auto: bfloat16 where it is
    fast (CUDA, a CPU with AMX or AVX512-BF16), else float32."""
    memory: Literal["none", "gru", "lstm"] = "none"
    """A recurrent core (torchrl GRUModule / LSTMModule, as wide as the trunk) between the trunk
    and the heads, trained on each robot's steps as sequences; needs observation.history: 1."""
    critic: Literal["decentralized", "centralized"] = "decentralized"
    """centralized: the value head also reads the mean of the teammates' trunk outputs (MAPPO-style;
    the actor stays decentralized); needs memory: none and a PPO loss."""
    goals: Literal["flat", "set"] = "flat"
    """flat: goal and teammate features through linear layers; set: one token per goal (the
    robot's and each teammate's features of it) through a DeepSets encoder with attention
    pooling (mrta.models.policy.GoalSet): the same function of any goal order."""


@dataclass(frozen=True)
class PPOConfig:
    loss: str = "ClipPPOLoss"
    """ClipPPOLoss, KLPENPPOLoss, PPOLoss, A2CLoss, or a LossModule as package.module:Class."""
    loss_kwargs: dict[str, Any] = field(default_factory=dict)
    """Extra keyword arguments for the loss module."""
    gamma: float = 0.99
    """Discount factor."""
    lmbda: float = 0.95
    """GAE lambda."""
    epochs: int = 2
    """Passes over each batch."""
    minibatch_size: int = 4096
    """Active agent-steps per gradient step."""
    microbatch_size: int = 0
    """Agent-steps per forward/backward pass within a minibatch, gradients summed over them
    (the same gradient step in less memory: the stacked 75-frame observations of a 4096-step
    minibatch are 0.9 GB); 0: the whole minibatch at once. Needs normalize_advantage: false
    (a microbatch cannot standardise over its minibatch)."""
    lr: float = 1e-3
    """Adam learning rate."""
    lr_decay: float = 0.97
    """Multiply the learning rate by this every lr_decay_steps optimizer steps (continuously)."""
    lr_decay_steps: int = 1000
    """Optimizer steps per lr_decay factor."""
    max_grad_norm: float = 0.5
    """Gradient clipping norm."""
    clip_epsilon: float = 0.2
    """PPO clip range (ClipPPOLoss)."""
    critic_coeff: float = 0.5
    """Value loss weight (c1)."""
    entropy_coeff: float = 0.01
    """Entropy bonus weight (c2)."""
    normalize_advantage: bool = True
    """Standardize advantages per minibatch."""


@dataclass(frozen=True)
class LoggerConfig:
    backend: Literal["csv", "wandb", "tensorboard", "none"] = "csv"
    """Where metrics go (torchrl loggers); wandb is offline unless wandb_mode says otherwise."""
    wandb_mode: Literal["offline", "online", "disabled"] = "offline"
    """wandb mode."""
    wandb_project: str = "mrta"
    """wandb project."""
    progress_bar: bool = True
    """A tqdm bar with frames, fps and success rate."""


@dataclass(frozen=True)
class CheckpointConfig:
    every_frames: int = 500_000
    """Write a checkpoint every this many environment steps (and at the end)."""
    keep_last: int = 3
    """Periodic checkpoints kept (the best by success rate is kept apart)."""


VALIDATION_SEED = 1001
"""Seeds the validation episodes (checkpoint choice, tuning, ablations); docs/results.md#seeds."""


@dataclass(frozen=True)
class ValidationConfig:
    every_frames: int = 0
    """Run deterministic validation episodes every this many environment steps (0: never), with the
    float32 policy scripts/eval.py runs; when on, best.pt is the checkpoint with the best
    validation success, not the best training window."""
    episodes: int = 200
    """Validation episodes per evaluation (the same episodes every time: a fixed seed)."""
    seed: int = VALIDATION_SEED
    """Seeds them; keep it apart from the seeds results are reported on."""
    num_envs: int = 100
    """Arenas run together (must divide episodes)."""
    final_stage_only: bool = True
    """With a curriculum, validate only once training is in its last stage: validation runs the
    target task, which an earlier stage's policy is not yet trained for, and each evaluation
    stops training while it runs."""


@dataclass(frozen=True)
class TrainConfig:
    exp_name: str = "run"
    """Names runs/<exp_name>/."""
    runs_dir: str = "runs"
    """Parent directory of run directories."""
    resume: str = "none"
    """none | auto (latest checkpoint of runs/<exp_name>) | a checkpoint path."""
    init_from: str = "none"
    """none (fresh weights) | a checkpoint path: start the network from its weights (not its
    optimizer, counters or curriculum), a fine-tune. A checkpoint trained without
    ``observation.movers`` or ``observation.assignment`` starts a network that has them as the same
    policy (the trunk's mover columns, the goal layer's assigned columns zero). Ignored when the run resumes (its own checkpoint holds the weights)."""
    seed: int = 0
    """Seeds torch, the environments and the collector."""
    device: str = "cpu"
    """Where the model trains and the environments run."""
    curriculum: str = "none"
    """none (train on env.scenario), a name under configs/curriculum/, or a YAML path."""
    env: EnvConfig = field(default_factory=EnvConfig)
    collector: CollectorConfig = field(default_factory=CollectorConfig)
    ray: RayConfig = field(default_factory=RayConfig)
    """The Ray cluster and its collectors (collector.backend=ray only)."""
    model: ModelCfg = field(default_factory=ModelCfg)
    ppo: PPOConfig = field(default_factory=PPOConfig)
    logger: LoggerConfig = field(default_factory=LoggerConfig)
    checkpoint: CheckpointConfig = field(default_factory=CheckpointConfig)
    eval: ValidationConfig = field(default_factory=ValidationConfig)
    """Periodic validation on the target task (env.scenario and env.overrides, new goals every
    episode; the policy alone, without env.deploy), logged as eval/*."""


_NAME = re.compile(r"^[A-Za-z0-9_.-]+$")


def _is_device(name: str) -> bool:
    """``name`` is ``cpu`` or a CUDA device torch parses (``cuda``, ``cuda:1``)."""
    import torch

    try:
        return torch.device(name).type in ("cpu", "cuda")
    except (RuntimeError, ValueError):
        return False


def validate(cfg: TrainConfig) -> TrainConfig:
    """Range checks, the scenario included; returns ``cfg``."""
    from mrta.envs import load_scenario

    def need(ok: bool, key: str, msg: str) -> None:
        if not ok:
            raise ConfigError(f"{key} {msg}")

    need(bool(_NAME.match(cfg.exp_name)), "exp_name", f"must be letters, digits, '_', '-' or '.', got {cfg.exp_name!r}")
    need(cfg.env.num_envs >= 1, "env.num_envs", f"must be >= 1, got {cfg.env.num_envs}")
    c = cfg.collector
    need(c.num_workers >= 0, "collector.num_workers", f"must be >= 0, got {c.num_workers}")
    need(c.threads_per_worker >= 1, "collector.threads_per_worker", f"must be >= 1, got {c.threads_per_worker}")
    backend = collector_backend(c)
    need(backend != "local" or c.num_workers == 0, "collector.num_workers",
         f"must be 0 with collector.backend=local, got {c.num_workers}")
    need(backend != "multiprocess" or c.num_workers >= 1, "collector.num_workers",
         f"must be >= 1 with collector.backend=multiprocess, got {c.num_workers}")
    need(backend != "ray" or c.num_workers == 0, "collector.num_workers",
         f"must be 0 with collector.backend=ray (ray.num_collectors sets the workers), got {c.num_workers}")
    if backend == "ray":
        check_ray(cfg.ray)
    workers = {"local": 1, "multiprocess": c.num_workers, "ray": cfg.ray.num_collectors}[backend]
    n_env = cfg.env.num_envs * workers
    need(c.frames_per_batch >= n_env and c.frames_per_batch % n_env == 0, "collector.frames_per_batch",
         f"must be a positive multiple of env.num_envs x workers = {n_env}, got {c.frames_per_batch}")
    need(c.total_frames >= c.frames_per_batch, "collector.total_frames",
         f"must be >= collector.frames_per_batch = {c.frames_per_batch}, got {c.total_frames}")
    p = cfg.ppo
    need(0 < p.gamma <= 1, "ppo.gamma", f"must be in (0, 1], got {p.gamma}")
    need(0 <= p.lmbda <= 1, "ppo.lmbda", f"must be in [0, 1], got {p.lmbda}")
    need(p.epochs >= 1, "ppo.epochs", f"must be >= 1, got {p.epochs}")
    need(p.minibatch_size >= 1, "ppo.minibatch_size", f"must be >= 1, got {p.minibatch_size}")
    need(p.microbatch_size >= 0, "ppo.microbatch_size", f"must be >= 0, got {p.microbatch_size}")
    need(cfg.model.critic == "decentralized" or (cfg.model.memory == "none" and "A2C" not in p.loss),
         "model.critic", f"centralized needs model.memory: none and a PPO loss, got memory {cfg.model.memory}, loss {p.loss}")
    need(not (p.microbatch_size and cfg.model.memory != "none"), "ppo.microbatch_size",
         f"applies to model.memory: none (a recurrent model learns on whole sequences), got {cfg.model.memory}")
    need(not (p.microbatch_size and p.normalize_advantage), "ppo.microbatch_size",
         "needs ppo.normalize_advantage: false (advantages are standardised per minibatch, not per microbatch)")
    need(p.lr > 0, "ppo.lr", f"must be > 0, got {p.lr}")
    need(0 < p.lr_decay <= 1, "ppo.lr_decay", f"must be in (0, 1], got {p.lr_decay}")
    need(p.lr_decay_steps >= 1, "ppo.lr_decay_steps", f"must be >= 1, got {p.lr_decay_steps}")
    need(p.max_grad_norm > 0, "ppo.max_grad_norm", f"must be > 0, got {p.max_grad_norm}")
    need(p.clip_epsilon > 0, "ppo.clip_epsilon", f"must be > 0, got {p.clip_epsilon}")
    need(p.critic_coeff >= 0, "ppo.critic_coeff", f"must be >= 0, got {p.critic_coeff}")
    need(p.entropy_coeff >= 0, "ppo.entropy_coeff", f"must be >= 0, got {p.entropy_coeff}")
    k = cfg.checkpoint
    need(k.every_frames >= 1, "checkpoint.every_frames", f"must be >= 1, got {k.every_frames}")
    need(k.keep_last >= 1, "checkpoint.keep_last", f"must be >= 1, got {k.keep_last}")
    v = cfg.eval
    need(v.every_frames >= 0, "eval.every_frames", f"must be >= 0, got {v.every_frames}")
    need(v.episodes >= 1, "eval.episodes", f"must be >= 1, got {v.episodes}")
    need(v.num_envs >= 1 and v.episodes % v.num_envs == 0, "eval.num_envs",
         f"must be >= 1 and divide eval.episodes={v.episodes}, got {v.num_envs}")
    need(_is_device(cfg.device), "device", f"must be cpu or cuda[:N], got {cfg.device!r}")
    for key, seed in (("seed", cfg.seed), ("eval.seed", cfg.eval.seed)):  # here, not in the dataclass: stored configs load
        coerce(seed, Seed, key)
    from mrta.train.losses import check_loss_kwargs, loss_class

    check_loss_kwargs(loss_class(p.loss), p.loss_kwargs)
    try:
        load_scenario(cfg.env.scenario, **cfg.env.overrides)
    except ConfigError as e:
        raise ConfigError(f"env: {e}") from None
    try:
        load_scenario(cfg.env.scenario, **deploy_overrides(cfg))
    except ConfigError as e:
        raise ConfigError(f"env.deploy: {e}") from None
    if cfg.curriculum != "none":
        from mrta.curriculum import load_curriculum

        load_curriculum(cfg.curriculum, load_scenario(cfg.env.scenario, **env_overrides(cfg)))
    return cfg


def collector_backend(c: CollectorConfig) -> str:
    """``c.backend`` with ``auto`` resolved: local for 0 workers, else multiprocess."""
    if c.backend == "auto":
        return "local" if c.num_workers == 0 else "multiprocess"
    return c.backend


def env_overrides(cfg: TrainConfig) -> dict[str, Any]:
    """The training environment's scenario overrides: ``env.overrides`` plus, with a curriculum,
    the obstacle slots its stages need (``slot_overrides``), so any preset runs any curriculum."""
    if cfg.curriculum == "none":
        return dict(cfg.env.overrides)
    from mrta.curriculum import load_curriculum, slot_overrides
    from mrta.envs import load_scenario

    base = load_scenario(cfg.env.scenario, **cfg.env.overrides)
    return merge(dict(cfg.env.overrides), slot_overrides(load_curriculum(cfg.curriculum), base))


def deploy_overrides(cfg: TrainConfig) -> dict[str, Any]:
    """The scenario overrides the trained policy runs under outside training: ``env.deploy`` with
    ``env.overrides`` on top, so a key the policy trained with keeps its value (a policy trained
    under a layer runs under it as it learned)."""
    return merge(dict(cfg.env.deploy), dict(cfg.env.overrides))


def load_train_config(args: list[str] | dict[str, Any]) -> TrainConfig:
    """The preset named by ``preset=`` (default ``default``) with the other overrides on top."""
    flat = parse_overrides(args) if isinstance(args, list) else dict(args)
    preset = flat.pop("preset", "default")
    path = Path(preset) if str(preset).endswith((".yaml", ".yml")) else TRAIN_DIR / f"{preset}.yaml"
    if not path.exists():
        known = sorted(p.stem for p in TRAIN_DIR.glob("*.yaml"))
        raise ConfigError(f"preset {preset!r}: no file {path} (shipped: {known})")
    base = load_yaml(path, "preset")
    over = nest(flat)
    data = merge(base, over)
    env = over.get("env")
    if isinstance(env, dict) and env.get("deploy") == {}:  # env.deploy={}: no layers outside training (a merge keeps the preset's)
        data["env"]["deploy"] = {}
    return validate(build(TrainConfig, data))


def config_to_yaml(cfg: TrainConfig) -> str:
    return yaml.safe_dump(to_dict(cfg), sort_keys=False)
