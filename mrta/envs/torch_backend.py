"""The torch backend (``sim.backend: torch``): the world's motion, contacts and lidar as batched
tensor kernels (``mrta.envs.physics``, ``mrta.envs.lidar``), compiled per ``sim.compile``.

Kinematic: a robot follows its command exactly until its first contact, where it stops; moving
obstacles follow their scripted paths. No Python loop over arenas or robots.
"""

from __future__ import annotations

import torch
from torch import Tensor

from mrta.envs import physics
from mrta.envs.compiling import compile_mode, compiled
from mrta.envs.lidar import Beams, Boxes, Circles, beam_kernel, cast_rays

FUSE_BEAMS = {"realize_reads_threshold": 100, "realize_opcount_threshold": 1000}
"""inductor options for the beam kernel: by default inductor writes a value read more than 4
times, or built from more than 30 ops, to a ``[B, R, N]`` buffer; with these thresholds every
intermediate of a beam stays in registers."""


class TorchBackend:
    """Steps and senses every arena of ``world`` (a ``mrta.envs.sim.World``) at once."""

    def __init__(self, world) -> None:
        self.world = world
        spec, B, dev = world.spec, world.B, world.device
        self.beams = Beams.full_circle(spec.lidar.beams, spec.lidar.range_min, spec.lidar.range_max, device=dev)
        self._eye = torch.eye(world.R, dtype=torch.bool, device=dev)
        # full batch: one static shape; reset subsets: any size, one dynamic compilation
        mode = compile_mode(spec.sim.compile, B)
        self._kernel = compiled(beam_kernel, mode, dynamic=False, options=FUSE_BEAMS)
        self._kernel_subset = compiled(beam_kernel, mode, dynamic=True, options=FUSE_BEAMS)
        self._substep = compiled(physics.substep, mode, dynamic=False)

    def reset(self, idx: Tensor) -> None:
        """Nothing to rebuild: the world's tensors are the state."""

    def sync(self) -> None:
        """Nothing to rebuild: the world's tensors are the state."""

    def picture(self, env_index: int) -> None:
        """None: the world's tensors are all there is to draw (``MultiRobotEnv.render``)."""

    def integrate(self, v: Tensor, omega: Tensor, acting: Tensor) -> tuple[Tensor, Tensor]:
        """Move robots and moving obstacles through one control period in ``spec.substeps``
        sub-steps; a robot stops at its first contact. Returns ``[B, R]`` which robots were
        still moving at the end, and which collided.

        Costs what the arenas contain: only the robot, obstacle and mover slots up to the last
        one active in any arena are stepped (``used_slots``); the slots after them are inactive
        everywhere, so they neither move nor touch anything, and keep their state."""
        world = self.world
        n_sub = world.spec.substeps
        dt = world.spec.episode.control_period / n_sub
        R, C, M, S = used_slots(world.robot_active, world.circ_active, world.mov_active, world.box_active)
        pos, yaw = world.robot_pos[:, :R], world.robot_yaw[:, :R]
        v, omega, active, done = v[:, :R], omega[:, :R], world.robot_active[:, :R], world.robot_done[:, :R]
        movers = physics.MovingDiscs(*(t[:, :M] for t in world.moving_discs()))
        st = world.static_shapes()
        statics = st._replace(box_pos=st.box_pos[:, :S], box_half=st.box_half[:, :S], box_yaw=st.box_yaw[:, :S],
                              box_active=st.box_active[:, :S], circ_pos=st.circ_pos[:, :C], circ_r=st.circ_r[:, :C],
                              circ_active=st.circ_active[:, :C])
        moving = acting[:, :R].clone()
        collided = torch.zeros_like(moving)
        waypoints = world.spec.moving_obstacles.motion == "waypoints"  # fixed for the run
        for _ in range(n_sub):
            # drawn for every slot, so a seed gives the same paths whatever the occupancy
            fresh = world.fresh_targets()[:, :M] if waypoints else movers.target
            pos, yaw, movers, hit = self._substep(
                pos, yaw, v=v, w=omega, moving=moving, robot_active=active, robot_done=done,
                robot_radius=world.spec.robots.radius, movers=movers, fresh_target=fresh, statics=statics, dt=dt,
                waypoints=waypoints,
            )
            collided |= hit
            moving &= ~hit
        world.robot_pos, world.robot_yaw = _fill(pos, world.robot_pos), _fill(yaw, world.robot_yaw)
        old = world.moving_discs()
        world.set_moving_discs(physics.MovingDiscs(*(_fill(new, o) for new, o in zip(movers, old, strict=True))))
        none = torch.zeros_like(acting)
        return _fill(moving, none), _fill(collided, none)

    def lidar(self, envs: Tensor | None = None) -> Tensor:
        """Noise-free ranges ``[b, R, beams]`` in ``[range_min, range_max]`` (0 for inactive
        robots), for all environments or those in ``envs``.

        Costs what the arenas contain: rays are cast only for the robot slots up to the last
        active one in any arena, against the shape slots up to the last active one of each kind
        in any arena (the spawner fills slots from the first; slots after those read nothing).
        Each occupancy compiles its kernel once (a curriculum has a few)."""
        world = self.world
        sel = slice(None) if envs is None else envs
        kernel = self._kernel if envs is None else self._kernel_subset
        # occupancy of the whole world, not of ``envs``: it changes with the stage, not with which
        # arenas reset (each occupancy compiles its own kernel)
        R, C, M, S = used_slots(world.robot_active, world.circ_active, world.mov_active, world.box_active)
        b = world.robot_pos[sel].shape[0]
        if R == 0:
            return world.robot_pos.new_zeros(b, world.R, world.spec.lidar.beams)
        rp, ract = world.robot_pos[sel][:, :R], world.robot_active[sel][:, :R]
        circles = Circles(
            torch.cat((world.circ_pos[sel][:, :C], world.mov_pos[sel][:, :M], rp), dim=1),
            torch.cat((world.circ_r[sel][:, :C], world.mov_r[sel][:, :M], torch.full_like(rp[..., 0], world.spec.robots.radius)), 1),
            torch.cat((world.circ_active[sel][:, :C], world.mov_active[sel][:, :M], ract), dim=1).unsqueeze(1).expand(-1, R, -1).clone(),
        )
        circles.visible[:, :, -R:] &= ~self._eye[:R, :R]  # a robot does not see itself
        boxes = Boxes(world.box_pos[sel][:, :S], world.box_half[sel][:, :S], world.box_yaw[sel][:, :S], world.box_active[sel][:, :S])
        ranges = cast_rays(rp, world.robot_yaw[sel][:, :R], circles, boxes, ract, world.arena_size[sel], self.beams, kernel=kernel)
        if R < world.R:  # the unused robot slots read 0, as inactive robots do
            ranges = torch.cat((ranges, ranges.new_zeros(b, world.R - R, ranges.shape[2])), dim=1)
        return ranges


def _fill(head: Tensor, full: Tensor) -> Tensor:
    """``head`` (the first slots, dim 1) followed by the rest of ``full``'s slots."""
    n = head.shape[1]
    return head if n == full.shape[1] else torch.cat((head, full[:, n:]), dim=1)


def used_slots(*active: Tensor) -> list[int]:
    """For each ``[b, n]`` activity mask, the number of slots up to the last one active in any row."""
    counts = [(a * torch.arange(1, a.shape[1] + 1, device=a.device)).amax() if a.numel() else a.new_zeros((), dtype=torch.long)
              for a in active]
    return torch.stack(counts).tolist()
