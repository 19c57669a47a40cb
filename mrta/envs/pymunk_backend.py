"""The pymunk backend (``sim.backend: pymunk``): contact physics, one ``pymunk.Space`` per arena.

``PymunkBackend`` gives a ``World`` its motion, contacts and lidar from pymunk instead of the
kinematic tensor kernels; spawning, goal claiming, episode rules, observations and rewards are
the world's own, so both backends read the same scenario, draw the same episodes from a seed
and produce the same keys. After every step the bodies' poses are copied back into the world's
tensors, which the rest of the environment reads.

Bodies (pymunk 7):

- a robot is a dynamic circle driven like pymunk's top-down ``tank.py`` example: a kinematic
  control body carries the commanded velocity and a pivot joint (no position correction) and a
  gear joint pull the robot along, their ``max_force`` acting as wheel friction. A new command
  takes effect at once (velocity-controlled wheels); within the control period the joints hold
  it against contacts;
- static obstacles and the four walls are static shapes;
- moving obstacles are kinematic bodies that follow the paths of ``physics.move_obstacles``
  (the same scripted motion as the torch backend), pushing any robot in their way;
- contacts are recorded by a ``Space.on_collision`` handler on the robots' collision type;
- the lidar casts ``Space.segment_query_first`` rays with a shape filter that skips the robot
  itself.

Everything here loops over arenas and bodies in Python, so its cost grows with the batch
where the torch backend's barely does (benchmarks/RESULTS.md): it is meant for checking
policies, not for training.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, field

import numpy as np
import pymunk
import torch
from torch import Tensor

from mrta.envs import physics

ROBOT, OBSTACLE, MOVER = 1, 2, 3
"""Collision types."""
ROBOT_MASS = 1.8
"""kg, a TurtleBot3 Waffle Pi."""
DRIVE_FORCE = 1000.0
"""N, the pivot joint's ``max_force``: how hard the wheels hold the commanded velocity."""
TURN_FORCE = 5000.0
"""N m, the gear joint's ``max_force``: how hard they hold the commanded turn rate."""
WALL_THICKNESS = 0.05
"""m, outside the arena: the walls' inner faces are the lines ``0`` and ``L``."""


@dataclass
class Arena:
    """One environment's space and the bodies that stand for the world's slots."""

    space: pymunk.Space
    robots: dict[int, tuple[pymunk.Body, pymunk.Body]] = field(default_factory=dict)
    """Robot slot -> (robot body, control body), active slots only."""
    movers: dict[int, pymunk.Body] = field(default_factory=dict)
    """Moving-obstacle slot -> kinematic body."""
    touched: set[int] = field(default_factory=set)
    """Robot slots in contact during the last physics step (filled by the collision handler)."""


class PymunkBackend:
    """Steps and senses ``world`` (a ``mrta.envs.sim.World``) with pymunk: see the module docstring."""

    DEVICES = ("cpu",)
    """pymunk steps on the CPU (``backends.backend_class`` refuses other devices)."""

    def __init__(self, world) -> None:
        self.world = world
        self.arenas: list[Arena | None] = [None] * world.B
        self._beam_angles = np.arange(world.spec.lidar.beams) * (2 * math.pi / world.spec.lidar.beams)

    # -- building the spaces -------------------------------------------------------------------
    def reset(self, idx: Tensor) -> None:
        for i in idx.tolist():
            self.arenas[i] = self._build(i)

    def _build(self, i: int) -> Arena:
        """A fresh space holding arena ``i`` exactly as the world's tensors describe it."""
        world = self.world
        space = pymunk.Space()
        space.collision_slop = 1e-4  # metres: the default 0.1 is a tenth of the arena's units
        arena = Arena(space)
        static = space.static_body
        L, t = float(world.arena_size[i]), WALL_THICKNESS
        corners = [(-t, -t), (L + t, -t), (L + t, L + t), (-t, L + t)]
        shapes: list[pymunk.Shape] = [pymunk.Segment(static, a, b, t) for a, b in zip(corners, corners[1:] + corners[:1], strict=True)]
        for k in world.circ_active[i].nonzero().flatten().tolist():
            shapes.append(pymunk.Circle(static, float(world.circ_r[i, k]), tuple(world.circ_pos[i, k].tolist())))
        for k in world.box_active[i].nonzero().flatten().tolist():
            (cx, cy), (hx, hy), yaw = world.box_pos[i, k].tolist(), world.box_half[i, k].tolist(), float(world.box_yaw[i, k])
            c, s = math.cos(yaw), math.sin(yaw)
            corners_box = [(cx + c * x - s * y, cy + s * x + c * y) for x, y in ((-hx, -hy), (hx, -hy), (hx, hy), (-hx, hy))]
            shapes.append(pymunk.Poly(static, corners_box))
        for shape in shapes:
            shape.collision_type = OBSTACLE
        space.add(*shapes)

        for k in world.mov_active[i].nonzero().flatten().tolist():
            body = pymunk.Body(body_type=pymunk.Body.KINEMATIC)
            body.position = tuple(world.mov_pos[i, k].tolist())
            shape = pymunk.Circle(body, float(world.mov_r[i, k]))
            shape.collision_type = MOVER
            space.add(body, shape)
            arena.movers[k] = body

        radius = world.spec.robots.radius
        for r in world.robot_active[i].nonzero().flatten().tolist():
            body = pymunk.Body(ROBOT_MASS, pymunk.moment_for_circle(ROBOT_MASS, 0, radius))
            body.position = tuple(world.robot_pos[i, r].tolist())
            body.angle = float(world.robot_yaw[i, r])
            shape = pymunk.Circle(body, radius)
            shape.collision_type = ROBOT
            shape.filter = pymunk.ShapeFilter(group=r + 1)  # its own lidar rays pass through it
            shape.slot = r
            control = pymunk.Body(body_type=pymunk.Body.KINEMATIC)
            control.position = body.position
            pivot = pymunk.PivotJoint(control, body, (0, 0), (0, 0))
            pivot.max_bias, pivot.max_force = 0.0, DRIVE_FORCE  # no position correction: friction only
            gear = pymunk.GearJoint(control, body, 0.0, 1.0)
            gear.error_bias, gear.max_bias, gear.max_force = 0.0, 1.2, TURN_FORCE
            space.add(body, shape, control, pivot, gear)
            arena.robots[r] = (body, control)

        def touch(arbiter: pymunk.Arbiter, space: pymunk.Space, data) -> None:
            for shape in arbiter.shapes:
                if shape.collision_type == ROBOT:
                    arena.touched.add(shape.slot)

        space.on_collision(ROBOT, None, pre_solve=touch)
        return arena

    # -- stepping ------------------------------------------------------------------------------
    def integrate(self, v: Tensor, omega: Tensor, acting: Tensor) -> tuple[Tensor, Tensor]:
        """One control period: ``spec.substeps`` world sub-steps of ``sim.pymunk_steps`` physics
        steps each; a robot's command stops at its first contact, as in the torch backend."""
        world = self.world
        spec = world.spec
        n_sub, k = spec.substeps, spec.sim.pymunk_steps
        dt = spec.episode.control_period / n_sub
        h = dt / k
        moving, collided = acting.clone(), torch.zeros_like(acting)
        waypoints = spec.moving_obstacles.motion == "waypoints"
        v_np, w_np = v.numpy().astype(float), omega.numpy().astype(float)
        move = moving.numpy().copy()
        stopped = np.zeros(move.shape, dtype=bool)
        pos, yaw = world.robot_pos.numpy().astype(float), world.robot_yaw.numpy().astype(float)
        for j in range(n_sub):
            # Moving obstacles: the scripted paths of the torch backend, computed for all arenas
            # at once, then followed at constant velocity over this sub-step's physics steps.
            fresh = world.fresh_targets() if waypoints else world.mov_target
            old_mov = world.mov_pos.numpy().astype(float)
            world.set_moving_discs(physics.move_obstacles(
                world.moving_discs(), fresh, world.robot_pos, world.robot_active & world.robot_done, spec.robots.radius,
                world.static_shapes(), dt, waypoints,
            ))
            new_mov = world.mov_pos.numpy().astype(float)
            for i, arena in enumerate(self.arenas):
                for m, body in arena.movers.items():
                    body.position = tuple(old_mov[i, m])
                    body.velocity = tuple((new_mov[i, m] - old_mov[i, m]) / dt)
                for s in range(k):
                    first = j == 0 and s == 0
                    for r, (body, control) in arena.robots.items():
                        if move[i, r]:
                            vr, wr = v_np[i, r], w_np[i, r]
                            if first:  # the wheels take a new command at once (midpoint heading)
                                th = body.angle + 0.5 * wr * h
                                body.velocity, body.angular_velocity = (vr * math.cos(th), vr * math.sin(th)), wr
                            # pymunk moves a body with the velocity it has *before* the solver runs,
                            # so the control body carries the velocity of the step after this one.
                            th = body.angle + 1.5 * wr * h
                            control.velocity, control.angular_velocity = (vr * math.cos(th), vr * math.sin(th)), wr
                        elif first or stopped[i, r]:  # parked, or just stopped by a contact
                            body.velocity = control.velocity = (0.0, 0.0)
                            body.angular_velocity = control.angular_velocity = 0.0
                            stopped[i, r] = False
                        control.angle = body.angle
                    arena.touched.clear()
                    arena.space.step(h)
                    for r in arena.touched:
                        if move[i, r]:
                            move[i, r] = False
                            stopped[i, r] = collided[i, r] = True
                for m, body in arena.movers.items():
                    body.position, body.velocity = tuple(new_mov[i, m]), (0.0, 0.0)
                for r, (body, _) in arena.robots.items():
                    pos[i, r] = body.position
                    yaw[i, r] = body.angle
        world.robot_pos = torch.as_tensor(pos, dtype=torch.float32)
        world.robot_yaw = torch.as_tensor(np.remainder(yaw + math.pi, 2 * math.pi) - math.pi, dtype=torch.float32)
        moving &= torch.as_tensor(move)
        return moving, collided

    # -- sensing -------------------------------------------------------------------------------
    def lidar(self, envs: Tensor | None = None) -> Tensor:
        world = self.world
        lid = world.spec.lidar
        idx = range(world.B) if envs is None else envs.tolist()
        out = np.zeros((len(idx), world.R, lid.beams), dtype=np.float32)
        reach = lid.range_max
        for n, i in enumerate(idx):
            arena = self.arenas[i]
            for r, (body, _) in arena.robots.items():
                x, y = body.position
                ang = self._beam_angles + body.angle
                ends = np.stack((x + reach * np.cos(ang), y + reach * np.sin(ang)), -1).tolist()
                filt = pymunk.ShapeFilter(group=r + 1)
                query = arena.space.segment_query_first
                row = out[n, r]
                for b, end in enumerate(ends):
                    hit = query((x, y), end, 0.0, filt)
                    row[b] = reach if hit is None else hit.alpha * reach
        active = world.robot_active[list(idx)].numpy()
        ranges = np.where(active[..., None], np.clip(out, lid.range_min, lid.range_max), 0.0)
        return torch.as_tensor(ranges, dtype=torch.float32)

    # -- pictures ------------------------------------------------------------------------------
    def picture(self, env_index: int = 0, ax=None):
        """Draw arena ``env_index``'s space with ``pymunk.matplotlib_util.DrawOptions`` (robots blue,
        moving obstacles green, static shapes grey) and its goals as red crosses; returns the axes."""
        world = self.world
        from matplotlib.figure import Figure
        from pymunk.matplotlib_util import DrawOptions

        if ax is None:
            ax = Figure(figsize=(5, 5)).add_subplot()
        L = float(world.arena_size[env_index])
        ax.set_xlim(-0.1, L + 0.1)
        ax.set_ylim(-0.1, L + 0.1)
        ax.set_aspect("equal")
        with warnings.catch_warnings():  # pymunk 7.1 marks DrawOptions deprecated; it still works
            warnings.simplefilter("ignore", DeprecationWarning)
            options = DrawOptions(ax)
        options.flags = DrawOptions.DRAW_SHAPES  # joints and contact points are drawn in pixel sizes
        self.arenas[env_index].space.debug_draw(options)
        goals = world.goal_pos[env_index][world.goal_active[env_index]].numpy()
        ax.plot(goals[:, 0], goals[:, 1], "x", color="tab:red", markersize=8, label="goals (not bodies)")
        ax.set_title(f"pymunk space, arena {env_index}, t = {float(world.time[env_index]):.1f} s")
        return ax

    def sync(self) -> None:
        world = self.world
        self.arenas = [self._build(i) for i in range(world.B)]
