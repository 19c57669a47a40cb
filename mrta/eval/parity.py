"""``python scripts/sim_parity.py scenario=full num_envs=16 steps=100 seed=0``

Drives the torch and the pymunk backend with the same seed (hence the same episodes) and the
same random action sequence (forward-biased, so robots travel and eventually touch things),
and reports how far they agree: pose and lidar differences while an arena is contact-free,
and the control step of each arena's first collision on each backend. An arena is compared
until its episode ends on either backend. Prints a JSON summary (also written to ``out=`` if
given, never over an existing file). Use it after changing a scenario or the physics.
"""

from __future__ import annotations

import json
import math
import sys
from dataclasses import dataclass
from pathlib import Path

import torch

from mrta.config import (
    ConfigError,
    Seed,
    build,
    cli_args,
    new_output,
    parse_overrides,
    print_result,
    to_dict,
)
from mrta.envs.actions import ACTION_BINS


@dataclass(frozen=True)
class ParityConfig:
    scenario: str = "full"
    """Scenario name under configs/scenarios/ or a YAML path."""
    num_envs: int = 16
    """Arenas compared."""
    steps: int = 100
    """Control steps (10 s at 0.1 s)."""
    seed: Seed = 0
    """Seeds the episodes and the actions."""
    lidar_tolerance: float = 0.01
    """m: a beam further apart than this counts as disagreeing."""
    out: str = ""
    """Optional JSON file for the summary."""


def run(cfg: ParityConfig) -> dict:
    """Step both backends together and collect the agreement statistics."""
    from mrta.envs import make_env

    envs = {b: make_env(cfg.scenario, num_envs=cfg.num_envs, sim={"backend": b}) for b in ("torch", "pymunk")}
    tds = {}
    for b, env in envs.items():
        env.set_seed(cfg.seed)
        tds[b] = env.reset()
    wt, wp = envs["torch"].world, envs["pymunk"].world
    B, R = cfg.num_envs, wt.R
    g = torch.Generator().manual_seed(cfg.seed)
    open_ = torch.ones(B, dtype=torch.bool)  # arenas still compared: no episode end on either backend
    clean = torch.ones(B, dtype=torch.bool)  # ... and no contact yet on either
    first_hit = {b: torch.full((B,), -1) for b in envs}
    pos_err = yaw_err = 0.0
    beams = off = clean_steps = 0
    for k in range(cfg.steps):
        action = envs["torch"].full_action_spec.zero()
        # forward bins (above the middle one, which stands still under symmetric bins) and any turn
        action["agents", "action", "linear"] = torch.randint(ACTION_BINS // 2 + 1, ACTION_BINS, (B, R), generator=g)
        action["agents", "action", "angular"] = torch.randint(0, ACTION_BINS, (B, R), generator=g)
        outs = {b: env.step(action.clone())["next"] for b, env in envs.items()}
        for b, out in outs.items():
            hit = out["agents", "collision"].squeeze(-1).any(-1) & open_
            first_hit[b] = torch.where(hit & (first_hit[b] < 0), k, first_hit[b])
            clean &= ~hit
        clean &= open_
        act = wt.robot_active & clean.unsqueeze(-1)
        if act.any():
            clean_steps += int(clean.sum())
            pos_err = max(pos_err, float((wt.robot_pos - wp.robot_pos).norm(dim=-1)[act].max()))
            dyaw = torch.remainder(wt.robot_yaw - wp.robot_yaw + math.pi, 2 * math.pi) - math.pi
            yaw_err = max(yaw_err, math.degrees(float(dyaw.abs()[act].max())))
            lt, lp = wt.lidar(), wp.lidar()
            beams += int(act.sum()) * lt.shape[-1]
            off += int(((lt - lp).abs() > cfg.lidar_tolerance)[act].sum())
        for out in outs.values():
            open_ &= ~out["done"].squeeze(-1)
    ht, hp = first_hit["torch"], first_hit["pymunk"]
    both = (ht >= 0) & (hp >= 0)
    delta = (ht - hp)[both].abs()
    return {
        "config": to_dict(cfg),
        "contact_free_arena_steps": clean_steps,
        "max_position_error_m": pos_err,
        "max_heading_error_deg": yaw_err,
        "lidar_beams_compared": beams,
        "lidar_beams_off": off,
        "lidar_beams_off_fraction": off / max(beams, 1),
        "arenas_with_collision": {"torch": int((ht >= 0).sum()), "pymunk": int((hp >= 0).sum()), "both": int(both.sum())},
        "first_collision_step_delta": {str(d): int((delta == d).sum()) for d in sorted(set(delta.tolist()))},
        "first_collision_step": {"torch": ht.tolist(), "pymunk": hp.tolist()},
    }


def main(argv: list[str] | None = None) -> int:
    args = cli_args(argv, __doc__)
    if args is None:
        return 0
    try:
        cfg = build(ParityConfig, parse_overrides(args))
        if cfg.num_envs < 1 or cfg.steps < 1:
            raise ConfigError(f"num_envs and steps must be >= 1, got {cfg.num_envs} and {cfg.steps}")
        if cfg.lidar_tolerance < 0:
            raise ConfigError(f"lidar_tolerance must be >= 0, got {cfg.lidar_tolerance}")
        if cfg.out:
            new_output("out", cfg.out)
        summary = run(cfg)
    except (ConfigError, ValueError) as e:
        print(f"sim_parity: error: {e}", file=sys.stderr)
        return 2
    text = json.dumps(summary, indent=2)
    if cfg.out:
        Path(cfg.out).parent.mkdir(parents=True, exist_ok=True)
        Path(cfg.out).write_text(text + "\n")
    return print_result(text)


if __name__ == "__main__":
    sys.exit(main())
