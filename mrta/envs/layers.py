"""The safety layers under the policy: each step's commands pass, in this order, the stall
recovery (``robots.stall_recovery``), the keep-out around goals other robots hold
(``robots.held_goal_margin``), the mover shield (``robots.mover_shield``) and the collision
monitor (``robots.stop_distance``). Each is off unless its key is set. The order is what each
layer guarantees: the recovery's turns are still judged by the shield and the monitor, keeping
off a held goal never outranks a mover, and the monitor caps whatever the shield chose.
``mrta.deploy.PolicyRunner`` applies the same chain on a robot (docs/paper-deviations.md).
"""

from __future__ import annotations

import torch
from torch import Tensor

from mrta.envs.actions import held_goal_speed, monitor_speed
from mrta.envs.lidar import beam_angles
from mrta.envs.observation import Observer
from mrta.envs.physics import MovingDiscs
from mrta.envs.recovery import StallRecovery
from mrta.envs.scenario import ScenarioSpec
from mrta.envs.shield import DelayedMovers, candidates, predicted, seen_by_scan, shield, tracked
from mrta.envs.sim import World
from mrta.envs.tracker import ScanTracker


class SafetyLayers:
    """The layers of one scenario for ``num_envs`` arenas; ``__call__`` filters a step's commands."""

    def __init__(self, spec: ScenarioSpec, num_envs: int, device: torch.device) -> None:
        self.spec = spec
        r = spec.robots
        self.recovery = None if r.stall_recovery is None else StallRecovery(
            num_envs, r.slots, seconds=r.stall_recovery, turn_rate=0.5 * r.max_angular_speed,
            dt=spec.episode.control_period, device=device)
        """The stall recovery of ``robots.stall_recovery`` (None: off); it keeps per-robot state."""
        self.shield_grid = candidates(r.max_linear_speed, r.max_angular_speed, device)
        """The mover shield's candidate commands."""
        delay = round(r.mover_shield_delay / spec.episode.control_period)
        self.delayed = DelayedMovers(delay, num_envs, device) if r.mover_shield is not None and delay > 0 else None
        """The movers the shield reads, ``robots.mover_shield_delay`` old (None: the current ones)."""
        self.scan_angles = beam_angles(spec.lidar.beams, device=device).view(spec.lidar_bins, -1).mean(-1)
        """Bearings of the observed (pooled) lidar readings in the robot frame, ``[bins]``."""
        self.tracker = None if r.mover_shield is None or r.mover_shield_tracks != "scan" else ScanTracker(
            num_envs, r.slots, radius=spec.moving_obstacles.radius, angles=self.scan_angles,
            range_max=spec.lidar.range_max, dt=spec.episode.control_period)
        """Each robot's tracks from its own scans (``robots.mover_shield_tracks: scan``; None: the
        simulator's movers)."""
        self.any = any(x is not None for x in (r.stall_recovery, r.held_goal_margin, r.mover_shield, r.stop_distance))
        """Whether any layer is on (off: ``__call__`` returns the commands as they are)."""

    def reset(self, idx: Tensor, robot_pos: Tensor) -> None:
        """Arenas ``idx`` restart (their robots at ``robot_pos``)."""
        if self.recovery is not None:
            self.recovery.reset(idx, robot_pos)
        if self.delayed is not None:
            self.delayed.reset(idx)
        if self.tracker is not None:
            self.tracker.reset(idx)

    def __call__(self, v: Tensor, omega: Tensor, w: World, observer: Observer) -> tuple[Tensor, Tensor]:
        """The ``[B, R]`` linear and angular commands the robots execute instead of ``v``, ``omega``,
        from the world's state and the observation the policy just read (its scan, goal distances
        and bearings)."""
        if not self.any:
            return v, omega
        r, dt = self.spec.robots, self.spec.episode.control_period
        driving = w.robot_active & ~w.robot_done
        if self.recovery is not None:
            v, omega = self.recovery(v, omega, w.robot_pos, driving, observer.state.lidar)
        if r.held_goal_margin is not None:
            v = held_goal_speed(v, omega, observer.state.dist, observer.state.bearing, w.goal_owner,
                                self.spec.goals.tolerance, r.held_goal_margin, dt)
        if r.mover_shield is not None:
            movers, known = self._shield_movers(w, observer)
            v, omega = shield(v, omega, w.robot_pos, w.robot_yaw, driving, r.radius, movers,
                              observer.state.lidar, self.scan_angles, self.spec.lidar.range_max, self.shield_grid,
                              horizon=r.mover_shield, margin=r.mover_shield_margin, dt=dt, known=known)
        if r.stop_distance is not None:  # the scan the policy just read, as the robot's monitor sees it
            v = monitor_speed(v, omega, observer.state.lidar, self.scan_angles, r.radius, r.stop_distance, dt)
        return v, omega

    def _shield_movers(self, w: World, observer: Observer) -> tuple[MovingDiscs, Tensor | None]:
        """The movers the shield reads (each robot's own tracks ``[B, R, K]``, or the arena's
        ``[B, M]`` as the ``mover_shield_*`` keys play a tracker on them) and, for the latter,
        which each robot knows of (None: all)."""
        r = self.spec.robots
        if self.tracker is not None:
            return self.tracker(w.robot_pos, w.robot_yaw, observer.state.lidar, w.robot_pos, w.robot_active), None
        movers = now = w.moving_discs()
        if self.delayed is not None:
            movers, age = self.delayed(movers)
            movers = predicted(movers, age * self.spec.episode.control_period)
        if r.mover_shield_position_noise or r.mover_shield_velocity_noise:
            movers = tracked(movers, r.mover_shield_position_noise, r.mover_shield_velocity_noise, w.generator)
        known = None
        if r.mover_shield_seen_only:  # the current scan tells which movers a tracker would report
            known = seen_by_scan(now, w.robot_pos, w.robot_yaw, observer.state.lidar, self.scan_angles,
                                 self.spec.lidar.range_max)
        return movers, known
