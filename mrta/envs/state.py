"""The arena state as data: one ``ArenaState`` of ``B`` arenas, grouped by entity.

Every group is a ``tensorclass`` with batch size ``[B]``, so the whole state clones in one call
(the world's copy-on-write at a reset), and a tensor of the wrong batch size cannot enter it.
``World`` keeps one and names its fields (``world.robot_pos`` is ``world.state.robots.pos``);
assigning a field of another shape is refused there (``World.__setattr__`` through
``STATE_FIELDS``).
"""

from __future__ import annotations

import torch
from tensordict import tensorclass
from torch import Tensor

from mrta.envs.scenario import ScenarioSpec


@tensorclass
class Robots:
    pos: Tensor
    """``[B, R, 2]`` positions (m)."""
    yaw: Tensor
    """``[B, R]`` headings (rad)."""
    active: Tensor
    """``[B, R]`` the slot is used in this episode."""
    done: Tensor
    """``[B, R]`` parked: claimed a goal, or crashed under ``end_agent``."""
    cmd: Tensor
    """``[B, R, 2]`` the last (v, w) actually applied."""
    cause: Tensor
    """``[B, R]`` what each robot first hit this episode (``physics.CONTACT_CAUSES``; 0: nothing)."""


@tensorclass
class Goals:
    pos: Tensor
    """``[B, G, 2]``."""
    active: Tensor
    """``[B, G]``."""
    owner: Tensor
    """``[B, G]`` the robot holding each goal (-1: free)."""


@tensorclass
class StaticObstacles:
    circ_pos: Tensor
    """``[B, C, 2]`` cylinder centres."""
    circ_r: Tensor
    """``[B, C]`` cylinder radii."""
    circ_active: Tensor
    """``[B, C]``."""
    box_pos: Tensor
    """``[B, S, 2]`` rectangle centres."""
    box_half: Tensor
    """``[B, S, 2]`` rectangle half-sides."""
    box_yaw: Tensor
    """``[B, S]`` rectangle yaw."""
    box_active: Tensor
    """``[B, S]``."""


@tensorclass
class Movers:
    pos: Tensor
    """``[B, M, 2]`` moving cylinder centres."""
    vel: Tensor
    """``[B, M, 2]`` their velocities."""
    target: Tensor
    """``[B, M, 2]`` their waypoints (``motion: waypoints``)."""
    r: Tensor
    """``[B, M]`` radii."""
    active: Tensor
    """``[B, M]``."""


@tensorclass
class Episode:
    time: Tensor
    """``[B]`` seconds since the episode started."""
    since_layout: Tensor
    """``[B]`` episodes since the layout was drawn."""
    last_success: Tensor
    """``[B]`` the last step ended the episode in success."""
    collision: Tensor
    """``[B]`` some robot collided since the episode started."""
    has_layout: Tensor
    """``[B]`` a layout was drawn (cleared by seeding: the next reset draws anew)."""
    arena_size: Tensor
    """``[B]`` the stage's arena side (m)."""
    t_max: Tensor
    """``[B]`` the stage's time limit (s)."""
    end_episode: Tensor
    """``[B]`` a collision ends the episode (else only the robot)."""
    tolerance: Tensor
    """``[B]`` the stage's goal reach radius (m)."""
    stage_id: Tensor
    """``[B]`` the stage this episode was drawn from."""


@tensorclass
class ArenaState:
    robots: Robots
    goals: Goals
    statics: StaticObstacles
    movers: Movers
    episode: Episode

    @classmethod
    def empty(cls, spec: ScenarioSpec, B: int, C: int, S: int, M: int, device: torch.device) -> ArenaState:
        """Nothing placed yet: every slot inactive, the stage parameters of ``spec``."""
        R, G = spec.robots.slots, spec.goals.slots
        z = lambda *shape, dtype=torch.float32: torch.zeros(B, *shape, dtype=dtype, device=device)  # noqa: E731
        flag = lambda *shape: z(*shape, dtype=torch.bool)  # noqa: E731
        full = lambda value: torch.full((B,), value, device=device)  # noqa: E731
        b = [B]
        return cls(
            robots=Robots(pos=z(R, 2), yaw=z(R), active=flag(R), done=flag(R), cmd=z(R, 2),
                          cause=z(R, dtype=torch.long), batch_size=b),
            goals=Goals(pos=z(G, 2), active=flag(G), owner=torch.full((B, G), -1, dtype=torch.long, device=device),
                        batch_size=b),
            statics=StaticObstacles(circ_pos=z(C, 2), circ_r=z(C), circ_active=flag(C), box_pos=z(S, 2), box_half=z(S, 2),
                                    box_yaw=z(S), box_active=flag(S), batch_size=b),
            movers=Movers(pos=z(M, 2), vel=z(M, 2), target=z(M, 2), r=z(M), active=flag(M), batch_size=b),
            episode=Episode(time=z(), since_layout=z(dtype=torch.long), last_success=flag(), collision=flag(),
                            has_layout=flag(), arena_size=full(spec.arena.size), t_max=full(spec.episode.t_max),
                            end_episode=full(spec.episode.collision_rule == "end_episode"),
                            tolerance=full(spec.goals.tolerance), stage_id=z(dtype=torch.long), batch_size=b),
            batch_size=b,
        )


STATE_FIELDS: dict[str, tuple[str, str]] = {
    "robot_pos": ("robots", "pos"), "robot_yaw": ("robots", "yaw"), "robot_active": ("robots", "active"),
    "robot_done": ("robots", "done"), "robot_cmd": ("robots", "cmd"), "robot_cause": ("robots", "cause"),
    "goal_pos": ("goals", "pos"), "goal_active": ("goals", "active"), "goal_owner": ("goals", "owner"),
    "circ_pos": ("statics", "circ_pos"), "circ_r": ("statics", "circ_r"), "circ_active": ("statics", "circ_active"),
    "box_pos": ("statics", "box_pos"), "box_half": ("statics", "box_half"), "box_yaw": ("statics", "box_yaw"),
    "box_active": ("statics", "box_active"),
    "mov_pos": ("movers", "pos"), "mov_vel": ("movers", "vel"), "mov_target": ("movers", "target"),
    "mov_r": ("movers", "r"), "mov_active": ("movers", "active"),
    "time": ("episode", "time"), "episodes_since_layout": ("episode", "since_layout"),
    "last_success": ("episode", "last_success"), "episode_collision": ("episode", "collision"),
    "has_layout": ("episode", "has_layout"), "arena_size": ("episode", "arena_size"), "t_max": ("episode", "t_max"),
    "end_episode": ("episode", "end_episode"), "tolerance": ("episode", "tolerance"), "stage_id": ("episode", "stage_id"),
}
"""The world's names for the state's fields: ``world.<name>`` is ``world.state.<group>.<field>``."""
