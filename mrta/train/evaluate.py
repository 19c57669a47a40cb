"""Evaluation episodes of a checkpoint: success, collision and timeout rates.

Each arena runs exactly ``episodes / arenas`` episodes and later ones are discarded, so arenas
whose episodes end early (collisions) are not over-represented. The policy is deterministic
(the most probable bin of each head) unless ``sample=True``.

    python -m mrta.train.evaluate checkpoint=runs/NAME/checkpoints/best.pt episodes=200 seed=1
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

import torch
from tensordict.nn import set_composite_lp_aggregate
from torchrl.envs.utils import ExplorationType, set_exploration_type

from mrta.collectors import EnvFactory
from mrta.config import ConfigError, build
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
    model = make_actor_critic(shapes, preset=cfg.model.preset)
    restore(model, state["model"], checkpoint)
    return model.eval(), cfg, shapes


def load_policy(checkpoint: str | Path):
    """The policy operator, training config and observation shapes stored in a checkpoint."""
    model, cfg, shapes = load_model(checkpoint)
    return model.get_policy_operator(), cfg, shapes


def evaluate(policy, env_factory: EnvFactory, *, episodes: int, seed: int, sample: bool = False) -> dict[str, Any]:
    """Run ``episodes`` episodes (a multiple of the factory's arenas) and summarise them."""
    set_composite_lp_aggregate(False).set()
    env = env_factory()
    arenas = env.batch_size[0]
    if episodes < 1 or episodes % arenas:
        raise ValueError(f"episodes must be a positive multiple of the {arenas} arenas, got {episodes}")
    per_arena = episodes // arenas
    env.set_seed(seed)
    counts = torch.zeros(arenas, dtype=torch.long)
    outcome = {"success": 0, "collision": 0, "timeout": 0}
    steps = []
    td = env.reset()
    mode = ExplorationType.RANDOM if sample else ExplorationType.DETERMINISTIC
    with torch.no_grad(), set_exploration_type(mode):
        while bool((counts < per_arena).any()):
            td = policy(td)
            out, td = env.step_and_maybe_reset(td)
            nxt = out["next"]
            done = nxt["done"].view(-1)
            keep = done & (counts < per_arena)
            if keep.any():
                outcome["success"] += int(nxt["success"].view(-1)[keep].sum())
                outcome["collision"] += int(nxt["agents", "collision"].squeeze(-1).any(-1)[keep].sum())
                outcome["timeout"] += int(nxt["truncated"].view(-1)[keep].sum())
                steps += nxt["agents", "observation", "time"][keep][:, :, 0].amax(-1).tolist()
            counts += done.long()
    env.close()
    n = arenas * per_arena
    return {
        "episodes": n,
        "success_rate": outcome["success"] / n,
        "collision_rate": outcome["collision"] / n,
        "timeout_rate": outcome["timeout"] / n,
        "mean_episode_seconds": sum(steps) / max(len(steps), 1),
    }


def main(argv: list[str] | None = None) -> int:
    args = parse_overrides(sys.argv[1:] if argv is None else argv)
    try:
        checkpoint = args.pop("checkpoint")
    except KeyError:
        print("mrta.train.evaluate: error: checkpoint=PATH is required", file=sys.stderr)
        return 2
    episodes, seed = int(args.pop("episodes", 100)), int(args.pop("seed", 1))
    num_envs = int(args.pop("num_envs", min(episodes, 50)))
    scenario = args.pop("scenario", None)
    sample = bool(args.pop("sample", False))
    if args:
        print(f"mrta.train.evaluate: error: unknown arguments {sorted(args)}", file=sys.stderr)
        return 2
    try:
        policy, cfg, _ = load_policy(checkpoint)
        factory = EnvFactory(scenario or cfg.env.scenario, cfg.env.overrides, num_envs, "cpu", False)
        report = evaluate(policy, factory, episodes=episodes, seed=seed, sample=sample)
    except (FileNotFoundError, ValueError, ConfigError) as e:
        print(f"mrta.train.evaluate: error: {e}", file=sys.stderr)
        return 2
    print(json.dumps(report, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
