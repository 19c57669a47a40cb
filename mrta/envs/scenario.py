"""The scenario specification: every number the simulator uses, validated before anything runs.

A scenario is a YAML file under ``configs/scenarios/`` (or a dict) with the sections of
``mrta.envs.scenario_sections``. Loading is strict, in the VMAS spirit: an unknown key, a wrong
type or an out-of-range value raises ``ScenarioError`` naming the offending field
(``lidar.range_max``), so a typo never silently falls back to a default.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from mrta.config import ConfigError, build, load_yaml, merge, nest, to_dict
from mrta.envs.scenario_sections import (
    Arena,
    Episode,
    Goals,
    Lidar,
    MovingObstacles,
    Observation,
    Reward,
    Robots,
    Sim,
    Spawn,
    StaticObstacles,
)

SCENARIO_DIR = Path(__file__).resolve().parents[2] / "configs" / "scenarios"


class ScenarioError(ConfigError):
    """A scenario field is unknown, of the wrong type, or out of range."""


@dataclass(frozen=True)
class ScenarioSpec:
    name: str = "custom"
    """Scenario name, for logs."""
    arena: Arena = field(default_factory=Arena)
    robots: Robots = field(default_factory=Robots)
    goals: Goals = field(default_factory=Goals)
    static_obstacles: StaticObstacles = field(default_factory=StaticObstacles)
    moving_obstacles: MovingObstacles = field(default_factory=MovingObstacles)
    spawn: Spawn = field(default_factory=Spawn)
    episode: Episode = field(default_factory=Episode)
    lidar: Lidar = field(default_factory=Lidar)
    observation: Observation = field(default_factory=Observation)
    reward: Reward = field(default_factory=Reward)
    sim: Sim = field(default_factory=Sim)

    # -- derived sizes (slots never change during a run) -------------------------------------
    @property
    def circle_slots(self) -> int:
        s = self.static_obstacles
        return s.circles if s.circle_slots is None else s.circle_slots

    @property
    def box_slots(self) -> int:
        s = self.static_obstacles
        return s.boxes if s.box_slots is None else s.box_slots

    @property
    def moving_slots(self) -> int:
        m = self.moving_obstacles
        return m.count if m.slots is None else m.slots

    @property
    def lidar_bins(self) -> int:
        o = self.observation
        return self.lidar.beams if o.lidar_bins is None else o.lidar_bins

    @property
    def substeps(self) -> int:
        if self.episode.substeps is not None:
            return self.episode.substeps
        dt = self.episode.control_period
        rel = (2 * self.robots.max_linear_speed + 2 * self.moving_obstacles.speed_range[1]) * dt
        thinnest = 2 * self.robots.radius + 2 * min(
            self.static_obstacles.box_half_size[0], self.static_obstacles.circle_radius[0]
        )
        return max(1, math.ceil(rel / (0.25 * thinnest)))

    def validate(self) -> ScenarioSpec:
        """Range checks that need more than one field; returns self for chaining."""
        _check_ranges(self)
        return self

    def replace(self, **overrides: Any) -> ScenarioSpec:
        """A copy with ``section.key=value`` (or whole-section dict) overrides, re-validated."""
        return from_dict(merge(to_dict(self), _nest(overrides), replace=("terms",)))


# -- loading --------------------------------------------------------------------------------


def from_dict(data: dict[str, Any]) -> ScenarioSpec:
    """Build and validate a spec from nested dicts; missing keys take their defaults."""
    if not isinstance(data, dict):
        raise ScenarioError(f"scenario must be a mapping, got {type(data).__name__}")
    try:
        return build(ScenarioSpec, data, "").validate()
    except ScenarioError:
        raise
    except ConfigError as e:
        raise ScenarioError(str(e)) from None


def load_scenario(scenario: str | Path | dict[str, Any] | ScenarioSpec, **overrides: Any) -> ScenarioSpec:
    """A spec from a name under ``configs/scenarios/``, a YAML path, a dict or a spec.

    ``overrides`` are ``section={...}`` dicts or ``"section.key"=value`` pairs applied on top.
    """
    if isinstance(scenario, ScenarioSpec):
        base = to_dict(scenario)
    elif isinstance(scenario, dict):
        base = scenario
    else:
        path = Path(scenario)
        if path.suffix not in (".yaml", ".yml"):
            path = SCENARIO_DIR / f"{scenario}.yaml"
        if not path.exists():
            known = sorted(p.stem for p in SCENARIO_DIR.glob("*.yaml"))
            raise ScenarioError(f"unknown scenario {str(scenario)!r}: no file {path} (shipped: {known})")
        try:
            base = load_yaml(path, "scenario")
        except ConfigError as e:
            raise ScenarioError(str(e)) from None
        base.setdefault("name", path.stem)
    return from_dict(merge(base, _nest(overrides), replace=("terms",)))


def _nest(overrides: dict[str, Any]) -> dict[str, Any]:
    try:
        return nest(overrides)
    except ConfigError as e:
        raise ScenarioError(str(e)) from None


def _check_ranges(s: ScenarioSpec) -> None:
    def need(ok: bool, key: str, msg: str) -> None:
        if not ok:
            raise ScenarioError(f"{key} {msg}")

    positive = {
        "arena.size": s.arena.size,
        "robots.radius": s.robots.radius,
        "robots.max_linear_speed": s.robots.max_linear_speed,
        "robots.max_angular_speed": s.robots.max_angular_speed,
        "goals.tolerance": s.goals.tolerance,
        "moving_obstacles.radius": s.moving_obstacles.radius,
        "episode.t_max": s.episode.t_max,
        "episode.control_period": s.episode.control_period,
        "lidar.range_max": s.lidar.range_max,
    }
    for key, v in positive.items():
        need(v > 0, key, f"must be > 0, got {v}")
    rev = s.robots.max_reverse_speed
    need(rev is None or 0 <= rev <= s.robots.max_linear_speed, "robots.max_reverse_speed",
         f"must be null or in [0, robots.max_linear_speed={s.robots.max_linear_speed}], got {rev}")
    stop = s.robots.stop_distance
    need(stop is None or stop > 0, "robots.stop_distance",
         f"must be null or > 0 (at 0 the disc may stop exactly touching, which is a contact), got {stop}")
    shield = s.robots.mover_shield
    need(shield is None or shield > 0, "robots.mover_shield", f"must be null or a horizon > 0 (s), got {shield}")
    need(s.robots.mover_shield_margin >= 0, "robots.mover_shield_margin",
         f"must be >= 0 (m), got {s.robots.mover_shield_margin}")
    delay = s.robots.mover_shield_delay
    need(math.isfinite(delay) and delay >= 0, "robots.mover_shield_delay", f"must be >= 0 (s), got {delay}")
    for key in ("mover_shield_position_noise", "mover_shield_velocity_noise"):
        std = getattr(s.robots, key)
        need(math.isfinite(std) and std >= 0, f"robots.{key}", f"must be a standard deviation >= 0, got {std}")
    need(s.robots.mover_shield_tracks in ("simulator", "scan"), "robots.mover_shield_tracks",
         f"must be simulator or scan, got {s.robots.mover_shield_tracks!r}")
    if s.robots.mover_shield_tracks == "scan":
        for key, default in (("mover_shield_delay", 0.0), ("mover_shield_seen_only", False),
                             ("mover_shield_position_noise", 0.0), ("mover_shield_velocity_noise", 0.0)):
            need(getattr(s.robots, key) == default, f"robots.{key}",
                 "plays a tracker on the simulator's movers: it does not apply with robots.mover_shield_tracks: scan "
                 "(set it to simulator; a trained policy runs on scan by default: env.deploy)")
    held = s.robots.held_goal_margin
    need(held is None or (math.isfinite(held) and held > 0), "robots.held_goal_margin",
         f"must be null or a margin > 0 (m), got {held}")
    turn = s.robots.stall_recovery
    need(turn is None or (math.isfinite(turn) and turn > 0), "robots.stall_recovery",
         f"must be null or a turn time > 0 (s), got {turn}")
    unmatched = s.reward.goal_unmatched
    need(unmatched is None or math.isfinite(unmatched), "reward.goal_unmatched", f"must be null or finite, got {unmatched}")
    non_negative = {
        "moving_obstacles.speed": s.moving_obstacles.speed_range[0],
        "lidar.range_min": s.lidar.range_min,
        "lidar.noise_std": s.lidar.noise_std,
        "spawn.obstacle_gap": s.spawn.obstacle_gap,
        "spawn.robot_clearance": s.spawn.robot_clearance,
        "spawn.goal_clearance": s.spawn.goal_clearance,
        "spawn.min_robot_goal_distance": s.spawn.min_robot_goal_distance,
        "spawn.moving_clearance": s.spawn.moving_clearance,
        "static_obstacles.circles": s.static_obstacles.circles,
        "static_obstacles.boxes": s.static_obstacles.boxes,
        "moving_obstacles.count": s.moving_obstacles.count,
    }
    for key, v in non_negative.items():
        need(v >= 0, key, f"must be >= 0, got {v}")
    for key, (lo, _) in {
        "static_obstacles.circle_radius": s.static_obstacles.circle_radius,
        "static_obstacles.box_half_size": s.static_obstacles.box_half_size,
    }.items():
        need(lo > 0, key, f"must be > 0, got low {lo}")
    need(s.robots.slots >= 1, "robots.slots", f"must be >= 1, got {s.robots.slots}")
    need(s.goals.slots >= 1, "goals.slots", f"must be >= 1, got {s.goals.slots}")
    need(1 <= s.robots.count <= s.robots.slots, "robots.count",
         f"must be in [1, robots.slots={s.robots.slots}], got {s.robots.count}")
    need(1 <= s.goals.count <= s.goals.slots, "goals.count",
         f"must be in [1, goals.slots={s.goals.slots}], got {s.goals.count}")
    need(s.goals.resample_every >= 1, "goals.resample_every", f"must be >= 1, got {s.goals.resample_every}")
    need(s.circle_slots >= s.static_obstacles.circles, "static_obstacles.circle_slots",
         f"must be >= circles={s.static_obstacles.circles}, got {s.circle_slots}")
    need(s.box_slots >= s.static_obstacles.boxes, "static_obstacles.box_slots",
         f"must be >= boxes={s.static_obstacles.boxes}, got {s.box_slots}")
    need(s.moving_slots >= s.moving_obstacles.count, "moving_obstacles.slots",
         f"must be >= count={s.moving_obstacles.count}, got {s.moving_slots}")
    need(s.lidar.range_min < s.lidar.range_max, "lidar.range_min",
         f"must be < lidar.range_max={s.lidar.range_max}, got {s.lidar.range_min}")
    need(s.lidar.beams >= 4, "lidar.beams", f"must be >= 4, got {s.lidar.beams}")
    need(s.observation.history >= 1, "observation.history", f"must be >= 1, got {s.observation.history}")
    need(s.observation.movers >= 0, "observation.movers", f"must be >= 0, got {s.observation.movers}")
    bins = s.lidar_bins
    need(bins >= 1 and s.lidar.beams % bins == 0, "observation.lidar_bins",
         f"must divide lidar.beams={s.lidar.beams}, got {bins}")
    if s.episode.substeps is not None:
        need(s.episode.substeps >= 1, "episode.substeps", f"must be >= 1, got {s.episode.substeps}")
    need(s.sim.pymunk_steps >= 1, "sim.pymunk_steps", f"must be >= 1, got {s.sim.pymunk_steps}")
    need(s.spawn.attempts >= 1, "spawn.attempts", f"must be >= 1, got {s.spawn.attempts}")
    need(s.spawn.rounds >= 1, "spawn.rounds", f"must be >= 1, got {s.spawn.rounds}")
    need(s.spawn.min_robot_goal_distance < 0.9 * s.arena.size * math.sqrt(2), "spawn.min_robot_goal_distance",
         f"{s.spawn.min_robot_goal_distance} m cannot fit in a {s.arena.size} m arena")
    mx = s.spawn.max_robot_goal_distance
    if mx is not None:
        need(mx > s.spawn.min_robot_goal_distance, "spawn.max_robot_goal_distance",
             f"must be > spawn.min_robot_goal_distance={s.spawn.min_robot_goal_distance}, got {mx}")
    # Area bound: the disks every entity needs cannot cover more than the arena.
    r = s.robots.radius
    need_area = math.pi * (
        s.static_obstacles.circles * (s.static_obstacles.circle_radius[1] + s.spawn.obstacle_gap / 2) ** 2
        + s.static_obstacles.boxes * (math.sqrt(2) * s.static_obstacles.box_half_size[1] + s.spawn.obstacle_gap / 2) ** 2
        + s.moving_obstacles.count * (s.moving_obstacles.radius + s.spawn.obstacle_gap / 2) ** 2
        + s.robots.count * (r + s.spawn.robot_clearance / 2) ** 2
        + s.goals.count * (r + s.spawn.goal_clearance / 2) ** 2
    )
    need(need_area < 0.6 * s.arena.size**2, "arena.size",
         f"{s.arena.size} m is too small for the requested robots, goals and obstacles "
         f"(they need about {need_area:.1f} m^2 of {s.arena.size**2:.1f} m^2; "
         f"reduce counts, sizes or clearances)")
