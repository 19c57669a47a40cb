"""A quick evaluation of a checkpoint, printed as JSON (no files written).

The environment and policy are built by ``scripts/eval.py``'s own code (``mrta.eval.cli``) and
the episodes run through its harness (``mrta.eval.runner``), so the same checkpoint, seed and
arenas give the same episodes and outcomes as ``scripts/eval.py``, which also writes reports
and pictures. The policy is deterministic (the most probable bin of each head) unless
``sample=True``.

    python -m mrta.train.evaluate checkpoint=runs/NAME/checkpoints/best.pt episodes=200 seed=1
"""

from __future__ import annotations

import json
import sys
from dataclasses import dataclass
from typing import Any

from mrta.config import ConfigError, Seed, build, cli_args, parse_overrides, print_result
from mrta.train.checkpoint import load_model, load_policy

__all__ = ["QuickEvalConfig", "evaluate", "load_model", "load_policy", "main"]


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
    seed: Seed = 1
    """Evaluation seed: never the validation or test seed when choosing (docs/results.md#seeds)."""
    num_envs: int = 0
    """Arenas run together; 0: the largest divisor of episodes up to 100 (as scripts/eval.py)."""
    scenario: str | None = None
    """Another scenario than the checkpoint's (same slots, lidar bins and history)."""
    sample: bool = False
    """Sample actions instead of the most probable bin of each head."""
    deploy: bool = True
    """Under the checkpoint's env.deploy overrides (the safety layers by default); false: the policy alone."""


def main(argv: list[str] | None = None) -> int:
    from mrta.eval.cli import build_run, load_eval_config

    args = cli_args(argv, __doc__)
    if args is None:
        return 0
    try:
        cfg = build(QuickEvalConfig, parse_overrides(args))
        if not cfg.checkpoint:
            raise ConfigError("checkpoint=PATH is required")
        if cfg.num_envs and cfg.episodes % cfg.num_envs:
            raise ConfigError(f"episodes={cfg.episodes} must be a multiple of num_envs={cfg.num_envs}")
        scenario = cfg.scenario or load_model(cfg.checkpoint)[1].env.scenario
        run = load_eval_config({"checkpoint": cfg.checkpoint, "episodes": cfg.episodes, "seed": cfg.seed,
                                "num_envs": cfg.num_envs, "scenario": scenario, "sample": cfg.sample, "deploy": cfg.deploy})
        env, policy = build_run(run)
        report = evaluate(policy, env, episodes=run.episodes, seed=run.seed, sample=run.sample)
        env.close()
    except (FileNotFoundError, ValueError, ConfigError) as e:
        print(f"mrta.train.evaluate: error: {e}", file=sys.stderr)
        return 2
    return print_result(json.dumps(report, indent=2))


if __name__ == "__main__":
    sys.exit(main())
