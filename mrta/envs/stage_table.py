"""The environment's stage table: which scenario parameters each arena's next reset draws.

A curriculum stage (``MultiRobotEnv.set_stage``) may change what a reset draws (counts, sizes,
speeds, arena size, T_max, the collision rule), never the shapes or the integration; with
``replay``, each reset instead draws, with probability ``replay_fraction``, one of the earlier
stages (uniformly), so a curriculum keeps rehearsing what it already taught. The world only
receives, per reset, each arena's stage id and the specs (``World.reset``).
"""

from __future__ import annotations

import torch
from torch import Tensor

from mrta.envs.scenario import ScenarioError, ScenarioSpec


class StageTable:
    """Stages by id for an environment built from ``base`` with the given obstacle slots; draws
    with ``generator`` (the world's: a seed fixes which stage each reset gets)."""

    def __init__(self, base: ScenarioSpec, slots: dict[str, int], generator: torch.Generator, device: torch.device) -> None:
        self.base, self.slots, self.generator, self.device = base, slots, generator, device
        self.specs: dict[int, ScenarioSpec] = {0: base}
        self.pending_id = 0
        self.replay_ids = torch.zeros(0, dtype=torch.long, device=device)
        self.replay_fraction = 0.0

    @property
    def pending(self) -> ScenarioSpec:
        """The stage the next resets use (replayed stages aside)."""
        return self.specs[self.pending_id]

    def set(self, stage: ScenarioSpec, stage_id: int, *, replay: dict[int, ScenarioSpec] | None = None,
            replay_fraction: float = 0.0) -> None:
        """Use ``stage`` from every arena's next reset on, replaying ``replay`` at ``replay_fraction``."""
        replay = {int(k): v for k, v in (replay or {}).items() if int(k) != int(stage_id)}
        if not 0.0 <= replay_fraction < 1.0:
            raise ScenarioError(f"stage {stage_id}: replay_fraction must be in [0, 1), got {replay_fraction}")
        if replay_fraction > 0 and not replay:
            raise ScenarioError(f"stage {stage_id}: replay_fraction={replay_fraction} but no earlier stage to replay")
        stages = {int(stage_id): stage, **replay}
        for sid, spec in stages.items():
            self.check(spec, sid)
        self.specs, self.pending_id = stages, int(stage_id)
        self.replay_ids = torch.tensor(sorted(replay), dtype=torch.long, device=self.device)
        self.replay_fraction = float(replay_fraction) if replay else 0.0

    def check(self, stage: ScenarioSpec, stage_id: int) -> None:
        """A stage may change what a reset draws, never the shapes or the integration."""
        base = self.base
        fixed = {
            "robots.slots": (stage.robots.slots, base.robots.slots),
            "goals.slots": (stage.goals.slots, base.goals.slots),
            "robots.radius": (stage.robots.radius, base.robots.radius),
            "lidar": (stage.lidar, base.lidar),
            "observation": (stage.observation, base.observation),
            "episode.control_period": (stage.episode.control_period, base.episode.control_period),
            "robots.max_linear_speed": (stage.robots.max_linear_speed, base.robots.max_linear_speed),
            "robots.max_angular_speed": (stage.robots.max_angular_speed, base.robots.max_angular_speed),
            "robots.max_reverse_speed": (stage.robots.max_reverse_speed, base.robots.max_reverse_speed),
            "robots.stop_distance": (stage.robots.stop_distance, base.robots.stop_distance),
            "robots.mover_shield": (stage.robots.mover_shield, base.robots.mover_shield),
            "robots.mover_shield_margin": (stage.robots.mover_shield_margin, base.robots.mover_shield_margin),
            "robots.stall_recovery": (stage.robots.stall_recovery, base.robots.stall_recovery),
            "robots.held_goal_margin": (stage.robots.held_goal_margin, base.robots.held_goal_margin),
            "moving_obstacles.motion": (stage.moving_obstacles.motion, base.moving_obstacles.motion),
            "sim": (stage.sim, base.sim),
        }
        for key, (new, old) in fixed.items():
            if new != old:
                raise ScenarioError(f"stage {stage_id}: {key} cannot change during a run ({old} -> {new})")
        if stage.substeps > base.substeps:
            raise ScenarioError(
                f"stage {stage_id}: episode.substeps: its moving obstacles need {stage.substeps} sub-steps, the "
                f"environment integrates {base.substeps}; build the environment from the fastest stage"
            )
        for key, n in (
            ("static_obstacles.circles", stage.static_obstacles.circles),
            ("static_obstacles.boxes", stage.static_obstacles.boxes),
            ("moving_obstacles.count", stage.moving_obstacles.count),
        ):
            if n > self.slots[key]:
                raise ScenarioError(f"stage {stage_id}: {key}={n} exceeds the environment's {self.slots[key]} slots")

    def draw(self, n: int) -> Tensor:
        """``[n]`` stage ids for ``n`` resetting arenas: the pending stage, or a replayed one."""
        sid = torch.full((n,), self.pending_id, dtype=torch.long, device=self.device)
        if self.replay_fraction > 0:
            replay = torch.rand(n, generator=self.generator, device=self.device) < self.replay_fraction
            pick = torch.randint(len(self.replay_ids), (n,), generator=self.generator, device=self.device)
            sid = torch.where(replay, self.replay_ids[pick], sid)
        return sid
