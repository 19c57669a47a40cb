"""The batched world: state tensors and one control step; motion, contacts and lidar come from
its backend, spawning from ``mrta.envs.spawn``, goal claims and episode ends from
``mrta.envs.rules``.

Everything is a tensor with a leading batch dimension ``B`` (``[B, R, ...]`` for robots), and
``step`` has no Python loop over environments or robots. The world knows nothing about
observations, rewards or learning; ``mrta.envs.env`` builds those on top of it.

Per-environment parameters that a curriculum stage changes (arena size, time limit, collision
rule, ...) are tensors ``[B]`` copied from the stage an environment resets into (the
environment's ``StageTable`` chooses it), so a stage change never touches an episode in progress.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor

from mrta.envs import physics, rules
from mrta.envs.backends import backend_class, make_backend
from mrta.envs.compiling import compile_mode, compiled
from mrta.envs.scenario import ScenarioSpec
from mrta.envs.spawn import Spawner
from mrta.envs.state import STATE_FIELDS, ArenaState


@dataclass
class StepEvents:
    """What happened to each robot during one control step (all ``[B, R]`` unless noted)."""

    acting: Tensor
    """Robots that were driving at the start of the step."""
    collided: Tensor
    """Robots that touched a wall, an obstacle or another robot."""
    cause: Tensor
    """What each colliding robot touched: a code into ``physics.CONTACT_CAUSES`` (0: no collision)."""
    struck: Tensor
    """Colliding robots whose own motion did not close the gap (standing, or moving away)."""
    claimed: Tensor
    """Robots that reached an unclaimed goal and claimed it."""
    occupied: Tensor
    """Robots within tolerance of a goal another robot holds (and claiming none)."""
    success: Tensor
    """``[B]`` every claimable goal is claimed."""
    terminated: Tensor
    """``[B]`` the episode ended (success, or a collision under ``end_episode``, or all robots stopped)."""
    truncated: Tensor
    """``[B]`` the time limit was reached first."""


class World:
    """State and rules of ``B`` independent arenas; motion, contacts and lidar come from its
    ``backend`` (``sim.backend``: ``mrta.envs.backends``). The state is one ``ArenaState``
    (``self.state``); ``self.robot_pos`` and the other ``STATE_FIELDS`` name its fields, and
    assigning one of another shape, dtype or device raises ``ValueError``."""

    def __getattr__(self, name: str):  # only for names not found otherwise: the state's fields
        field = STATE_FIELDS.get(name)
        if field is None or "state" not in self.__dict__:
            raise AttributeError(f"{type(self).__name__!r} object has no attribute {name!r}")
        return getattr(getattr(self.state, field[0]), field[1])

    def __setattr__(self, name: str, value) -> None:
        field = STATE_FIELDS.get(name)
        if field is None:
            return object.__setattr__(self, name, value)
        group = getattr(self.state, field[0])
        old = getattr(group, field[1])
        if value.shape != old.shape or value.dtype != old.dtype or value.device != old.device:
            raise ValueError(f"World.{name}: {value.dtype} {tuple(value.shape)} on {value.device}, expected "
                             f"{old.dtype} {tuple(old.shape)} on {old.device}")
        setattr(group, field[1], value)

    def __init__(self, spec: ScenarioSpec, num_envs: int, device: torch.device | str = "cpu") -> None:
        self.spec = spec
        self.B = num_envs
        self.device = torch.device(device)
        backend_class(spec.sim.backend, self.device)  # a backend that cannot run there fails first
        self.R, self.G = spec.robots.slots, spec.goals.slots
        self.C, self.S, self.M = spec.circle_slots, spec.box_slots, spec.moving_slots
        self.generator = torch.Generator(device=self.device)
        self.generator.manual_seed(0)
        self.state = ArenaState.empty(spec, self.B, self.C, self.S, self.M, self.device)
        """Everything that changes during an episode; ``world.<name>`` of ``STATE_FIELDS`` reads
        and writes its fields."""
        self._static_gap_fn = compiled(physics.static_gap, compile_mode(spec.sim.compile, self.B), dynamic=True)
        self.spawner = Spawner(self)
        self.backend = make_backend(self)  # last: it may read everything above

    def sync(self) -> None:
        """Make the backend follow state tensors that were edited by hand."""
        self.backend.sync()

    # -- reset and spawning --------------------------------------------------------------------
    def reset(self, mask: Tensor, stage_ids: Tensor | None = None, stages: dict[int, ScenarioSpec] | None = None) -> None:
        """Start a new episode in every environment where ``mask`` (``[B]`` bool) holds, each
        from the parameters ``stages[stage_ids[k]]`` (the environment's stage table draws them;
        by default this world's own scenario, as stage 0)."""
        idx = mask.nonzero().squeeze(-1)
        if idx.numel() == 0:
            return
        # Copy-on-write: the previous step's output may still hold views of these tensors (the
        # collector reads a step's "next" after the partial reset that follows it).
        self.state = self.state.clone()
        stages = {0: self.spec} if stages is None else stages
        if stage_ids is None:
            self._reset_stage(idx, 0, stages[0])
        else:
            for s in stage_ids.unique().tolist():
                self._reset_stage(idx[stage_ids == s], s, stages[s])
        self.backend.reset(idx)

    def _reset_stage(self, idx: Tensor, stage_id: int, st: ScenarioSpec) -> None:
        """New episodes of stage ``stage_id`` (parameters ``st``) in the environments ``idx``."""
        layout = rules.relayout(st.goals, self.state.episode[idx], stage_id)
        self.arena_size[idx] = st.arena.size
        self.t_max[idx] = st.episode.t_max
        self.end_episode[idx] = st.episode.collision_rule == "end_episode"
        self.tolerance[idx] = st.goals.tolerance
        self.stage_id[idx] = stage_id
        self.episodes_since_layout[idx] = layout.since_layout
        self.spawner.spawn(idx, idx[layout.new], st)
        self.has_layout[idx] = True
        self.time[idx] = 0.0
        self.last_success[idx] = False
        self.episode_collision[idx] = False
        self.robot_cause[idx] = 0

    # -- stepping ------------------------------------------------------------------------------
    def step(self, v: Tensor, w: Tensor) -> StepEvents:
        """Advance every arena by one control period with linear ``v`` and angular ``w`` (``[B, R]``)."""
        spec = self.spec
        acting = self.robot_active & ~self.robot_done
        v = torch.where(acting, v, 0.0)
        w = torch.where(acting, w, 0.0)
        moving, collided = self.backend.integrate(v, w, acting)
        cause, struck = self._contact_causes(v, collided)
        self.robot_cmd = torch.stack((v * moving, w * moving), -1)
        self.time = self.time + spec.episode.control_period

        state = self.state
        claims = rules.claim_goals(state.robots, state.goals, state.episode, moving)
        self.goal_owner, claimed = claims.owner, claims.claimed
        end = rules.episode_end(state.robots, state.goals, state.episode, claimed, collided)
        self.robot_done, success = end.robot_done, end.success
        self.last_success = success
        record = rules.record_collisions(state.robots, state.episode, collided, cause)
        self.episode_collision, self.robot_cause = record.collision, record.cause
        return StepEvents(acting, collided, cause, struck, claimed, claims.occupied, success, end.terminated, end.truncated)

    def _contact_causes(self, v: Tensor, collided: Tensor) -> tuple[Tensor, Tensor]:
        """``physics.contact_causes`` of the arenas where some robot collided only (a few per
        step), so its cost follows the collisions, not the batch."""
        cause = torch.zeros_like(collided, dtype=torch.long)
        struck = torch.zeros_like(collided)
        rows = collided.any(-1).nonzero().squeeze(-1)
        if rows.numel():
            cause[rows], struck[rows] = physics.contact_causes(
                self.robot_pos[rows], self.robot_yaw[rows], v[rows], collided[rows], self.robot_active[rows],
                self.spec.robots.radius, self.moving_discs(rows), self.static_shapes(rows),
            )
        return cause, struck

    def _rand(self, *shape: int) -> Tensor:
        return torch.rand(*shape, generator=self.generator, device=self.device)

    def fresh_targets(self) -> Tensor:
        """``[B, M, 2]`` random waypoints, 0.5 m from the walls (drawn every sub-step: both backends
        draw them alike, so a seed gives both the same episodes)."""
        return self._rand(self.B, self.M, 2) * (self.arena_size.view(-1, 1, 1) - 1.0) + 0.5

    def static_gap(self, p: Tensor, envs: Tensor) -> Tensor:
        """Free distance ``[n, A]`` from points ``[n, A, 2]`` to the static obstacles and walls of
        the environments ``envs`` (``[n]``)."""
        return self._static_gap_fn(p, self.static_shapes(envs))

    def static_shapes(self, envs: Tensor | slice = slice(None)) -> physics.StaticShapes:
        """The static obstacles and arena size of all environments or of ``envs``."""
        return physics.StaticShapes(
            self.box_pos[envs], self.box_half[envs], self.box_yaw[envs], self.box_active[envs],
            self.circ_pos[envs], self.circ_r[envs], self.circ_active[envs], self.arena_size[envs],
        )

    def moving_discs(self, envs: Tensor | slice = slice(None)) -> physics.MovingDiscs:
        """The moving obstacles of all environments or of ``envs``."""
        return physics.MovingDiscs(self.mov_pos[envs], self.mov_vel[envs], self.mov_r[envs], self.mov_active[envs],
                                   self.mov_target[envs])

    def set_moving_discs(self, movers: physics.MovingDiscs) -> None:
        """Write back moved obstacles (positions, velocities, targets) of every environment."""
        self.mov_pos, self.mov_vel, self.mov_target = movers.pos, movers.vel, movers.target

    def robot_contacts(self) -> Tensor:
        """``[B, R]`` active robots touching a wall, an obstacle or another robot right now."""
        hit = physics.robot_hits(self.robot_pos, self.robot_active, self.spec.robots.radius, self.moving_discs(),
                                 self.static_shapes())
        return hit & self.robot_active

    # -- sensing -------------------------------------------------------------------------------
    def lidar(self, envs: Tensor | None = None) -> Tensor:
        """Noise-free ranges ``[b, R, beams]`` in ``[range_min, range_max]`` (0 for inactive
        robots), for all environments or those in ``envs``, from the backend."""
        return self.backend.lidar(envs)
