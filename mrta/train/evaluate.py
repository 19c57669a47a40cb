"""Loading a checkpoint's model, and a quick evaluation printed as JSON (no files written).

The episodes run through the evaluation harness (``mrta.eval.runner``), so they are the same
episodes, with the same outcome definitions, as ``scripts/eval.py`` with the same seed (which
also writes reports and pictures). The policy is deterministic (the most probable bin of each
head) unless ``sample=True``.

    python -m mrta.train.evaluate checkpoint=runs/NAME/checkpoints/best.pt episodes=200 seed=1
"""

from __future__ import annotations

import json
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from mrta.config import ConfigError, build, cli_args, merge, print_result
from mrta.envs import make_env
from mrta.models import ObservationShapes, make_actor_critic
from mrta.train.checkpoint import CheckpointError, load, restore
from mrta.train.config import TrainConfig, parse_overrides


def load_model(checkpoint: str | Path):
    """The actor-critic (in eval mode), training config and observation shapes stored in a
    checkpoint; ``CheckpointError`` for a file that is not one."""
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


def evaluate(policy, env, *, episodes: int, seed: int, sample: bool = False) -> dict[str, Any]:
    """``episodes`` episodes (a multiple of ``env``'s arenas) through the evaluation harness
    (``mrta.eval.runner``: the same episodes and outcome definitions as ``scripts/eval.py``),
    summarised as success, collision and timeout rates."""
    from mrta.eval.metrics import summarize
    from mrta.eval.runner import run_episodes

    result = run_episodes(env, policy, episodes=episodes, seed=seed, sample=sample)
    s = summarize(result.episodes, seed=seed)
    keys = ("episodes", "success_rate", "success_rate_ci95", "collision_rate", "timeout_rate", "makespan_mean")
    return {k: s[k] for k in keys} | {"mean_episode_seconds": s["mean_episode_seconds"]}


@dataclass(frozen=True)
class QuickEvalConfig:
    checkpoint: str = ""
    """The training checkpoint to evaluate (required)."""
    episodes: int = 100
    """Episodes (a multiple of num_envs)."""
    seed: int = 1
    """Evaluation seed: never the validation or test seed when choosing (docs/results.md#seeds)."""
    num_envs: int = 0
    """Arenas run together (0: min(episodes, 50))."""
    scenario: str | None = None
    """Another scenario than the checkpoint's (same slots, lidar bins and history)."""
    sample: bool = False
    """Sample actions instead of the most probable bin of each head."""


def main(argv: list[str] | None = None) -> int:
    args = cli_args(argv, __doc__)
    if args is None:
        return 0
    try:
        cfg = build(QuickEvalConfig, parse_overrides(args))
        if not cfg.checkpoint:
            raise ConfigError("checkpoint=PATH is required")
        if cfg.episodes < 1 or cfg.num_envs < 0:
            raise ConfigError(f"episodes must be >= 1 and num_envs >= 0, got {cfg.episodes} and {cfg.num_envs}")
        num_envs = cfg.num_envs or min(cfg.episodes, 50)
        if cfg.episodes % num_envs:
            raise ConfigError(f"episodes={cfg.episodes} must be a multiple of num_envs={num_envs}")
        policy, train_cfg, _ = load_policy(cfg.checkpoint)
        from mrta.eval.runner import PROTOCOLS

        over = merge(dict(train_cfg.env.overrides), PROTOCOLS["independent"])
        env = make_env(cfg.scenario or train_cfg.env.scenario, num_envs=num_envs, **over)
        report = evaluate(policy, env, episodes=cfg.episodes, seed=cfg.seed, sample=cfg.sample)
        env.close()
    except (FileNotFoundError, ValueError, ConfigError) as e:
        print(f"mrta.train.evaluate: error: {e}", file=sys.stderr)
        return 2
    return print_result(json.dumps(report, indent=2))


if __name__ == "__main__":
    sys.exit(main())
