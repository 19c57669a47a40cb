"""Classical baselines a roboticist would run: optimal assignment + a navground behaviour per robot.

``orca``, ``hl`` and ``hrvo``: every step the free goals are assigned to the driving robots by
``assign_goals`` (Hungarian on straight-line distances, re-solved every step), and each robot
is driven to its goal by one navground (https://idsia-robotics.github.io/navground/)
collision-avoidance behaviour: ``ORCA`` (optimal reciprocal collision avoidance), ``HL``
(Guzzi et al.'s human-like velocity-space planner) or ``HRVO`` (hybrid reciprocal velocity
obstacles), on differential-drive kinematics with the TurtleBot3's wheel axis (0.287 m) whose
feasible commands are the simulated robot's: forward speed up to ``max_linear_speed``, turn
rate up to ``max_angular_speed``, both at once (the learned policy's command space).

Information (``info``):

* ``privileged``: the true positions and velocities of the other robots (parked ones standing)
  and of the moving obstacles as neighbours, the cylinders as discs, the rectangles' sides and
  the walls as line segments: the best a classical stack can do with perfect perception.
  navground's HRVO avoids neighbours only, so for ``hrvo`` the cylinders and rectangles (by
  their circumscribed discs) are given as standing neighbours too; it has no notion of walls.
* ``lidar``: what the robot itself has, its newest scan (the observation's lidar, noise
  included) and its own pose (odometry): ``ScanPerception`` splits the scan into clusters,
  tracks the small ones from step to step, and gives those that move as neighbours with their
  estimated velocity, every third scan point of the rest as a static point.

Commands go through the same 17 x 17 action bins as the learned policy (the nearest bin of each
head) unless ``quantize=False``, which sends the twist itself (``TWIST_KEY``) to measure what
the bins cost. Each behaviour's parameters (``NavgroundParams``) were tuned on validation
episodes (docs/results.md); the chosen values are ``TUNED``, which ``scripts/eval.py`` uses
with any ``navground.*`` override on top.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np
import torch
from tensordict import TensorDictBase

from mrta.config import require_extra
from mrta.envs.actions import ACTION_BINS, TWIST_KEY, bin_speeds
from mrta.envs.env import MultiRobotEnv
from mrta.eval.baselines import assign_goals

BEHAVIORS = {"orca": "ORCA", "hl": "HL", "hrvo": "HRVO"}
"""Baseline name -> navground behaviour type."""
NEIGHBOURS_ONLY = {"hrvo"}
"""Behaviours that ignore ``static_obstacles`` and ``line_obstacles``."""
CORNER_RADIUS = 0.01
"""m: a small disc on each rectangle corner (HL's line-segment distance misses the corners)."""
WHEEL_AXIS = 0.287
"""m, TurtleBot3 Waffle Pi."""


def nearest_bins(twist: np.ndarray, lin_speeds: np.ndarray, ang_speeds: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The action bins ``[...]`` nearest to ``twist`` ``[..., 2]`` (m/s, rad/s), head by head."""
    lin = np.abs(twist[..., :1] - lin_speeds).argmin(-1)
    ang = np.abs(twist[..., 1:] - ang_speeds).argmin(-1)
    return lin, ang


@dataclass(frozen=True)
class NavgroundParams:
    """The behaviours' parameters (navground's names)."""

    horizon: float = 2.0
    """m: how far ahead obstacles are considered."""
    safety_margin: float = 0.05
    """m: extra clearance kept around the robot's radius."""
    tau: float = 0.125
    """s: HL's relaxation time towards the desired velocity."""
    rotation_tau: float = 0.5
    """s: relaxation time of the turn towards the desired heading (every behaviour)."""
    time_horizon: float = 2.0
    """s: ORCA's time horizon."""
    aperture: float = 3.141592653589793
    """rad, HL: half-width of the fan of headings it evaluates around the robot's own (pi: all).
    A narrower fan keeps the chosen direction near the heading a differential drive can follow."""
    effective_center: bool = False
    """ORCA: plan for a point ahead of the wheel axis (navground's holonomic approximation of a
    differential drive) instead of the robot's centre."""


TUNED: dict[str, NavgroundParams] = {
    "orca": NavgroundParams(safety_margin=0.02),
    "hl": NavgroundParams(safety_margin=0.02, horizon=3.0),
    "hrvo": NavgroundParams(safety_margin=0.05),
}
"""Each behaviour's parameters chosen on validation episodes (seed 1001; docs/results.md)."""


class ScanPerception:
    """Obstacles one robot estimates from its own scan and pose, step after step.

    A cluster is a run of neighbouring beams that hit something within ``break_m`` of each
    other. Clusters at most ``small_m`` across (cylinders and robots seen from one side) are
    matched to the nearest one of the previous step within ``match_m``; their velocity is the
    centroid's displacement per step, averaged with the previous estimate. A small cluster
    moving faster than ``moving_mps`` becomes a neighbour (centre: the centroid pushed back by
    a quarter of its width, radius: half its width); every ``stride``-th point of every other
    cluster is a static point.
    """

    def __init__(self, beam_angles: np.ndarray, range_max: float, dt: float, *, break_m: float = 0.12,
                 small_m: float = 0.5, match_m: float = 0.12, moving_mps: float = 0.08, stride: int = 3) -> None:
        self.cos, self.sin = np.cos(beam_angles), np.sin(beam_angles)
        self.range_max, self.dt = range_max, dt
        self.break_m, self.small_m, self.match_m, self.moving_mps, self.stride = break_m, small_m, match_m, moving_mps, stride
        self.reset()

    def reset(self) -> None:
        self.prev = np.zeros((0, 2))
        self.prev_vel = np.zeros((0, 2))

    def __call__(self, ranges: np.ndarray, pos: np.ndarray, yaw: float) -> tuple[np.ndarray, list[tuple]]:
        """Static points ``[n, 2]`` and moving ``(centre, radius, velocity)`` in world coordinates."""
        hit = ranges < self.range_max - 1e-3
        c, s = math.cos(yaw), math.sin(yaw)
        bx, by = self.cos * c - self.sin * s, self.sin * c + self.cos * s
        pts = pos + ranges[:, None] * np.stack((bx, by), -1)
        gap = np.linalg.norm(np.diff(pts, axis=0), axis=-1) > self.break_m
        starts = np.concatenate(([True], gap | ~hit[1:] | ~hit[:-1]))
        label = np.cumsum(starts)
        static, movers, centres, vels = [], [], [], []
        for lab in np.unique(label[hit]):
            idx = np.nonzero((label == lab) & hit)[0]
            p = pts[idx]
            width = float(np.linalg.norm(p[-1] - p[0]))
            if width > self.small_m or len(idx) < 2:
                static.append(p[:: self.stride])
                continue
            out = p.mean(0) - pos
            centre = p.mean(0) + out / max(np.linalg.norm(out), 1e-6) * width / 4
            vel = np.zeros(2)
            if len(self.prev):
                d = np.linalg.norm(self.prev - centre, axis=-1)
                j = int(d.argmin())
                if d[j] < self.match_m:
                    vel = 0.5 * (centre - self.prev[j]) / self.dt + 0.5 * self.prev_vel[j]
            centres.append(centre)
            vels.append(vel)
            if np.linalg.norm(vel) > self.moving_mps:
                movers.append((centre, max(width / 2, 0.1), vel))
            else:
                static.append(p[:: self.stride])
        self.prev = np.array(centres).reshape(-1, 2)
        self.prev_vel = np.array(vels).reshape(-1, 2)
        return (np.concatenate(static) if static else np.zeros((0, 2))), movers


class NavgroundPolicy:
    """Hungarian assignment + one navground behaviour per robot, as a ``td -> td`` callable.

    Reads the true world state from ``env.snapshot()`` (``info="privileged"``), so it is bound
    to one environment.
    """

    def __init__(self, env: MultiRobotEnv, name: Literal["orca", "hl", "hrvo"], *,
                 info: Literal["privileged", "lidar"] = "privileged", quantize: bool = True,
                 params: NavgroundParams | None = None) -> None:
        if name not in BEHAVIORS:
            raise ValueError(f"unknown navground baseline {name!r}: {sorted(BEHAVIORS)}")
        if info not in ("privileged", "lidar"):
            raise ValueError(f"info={info!r}: privileged or lidar")
        require_extra("navground", "policy=orca|hl|hrvo", "baselines")
        import navground.core as core

        self.core, self.env, self.name, self.quantize, self.info = core, env, name, quantize, info
        self.params = params or NavgroundParams()
        spec = env.spec
        self.radius, self.dt = spec.robots.radius, spec.episode.control_period
        v_max, w_max = spec.robots.max_linear_speed, spec.robots.max_angular_speed
        B, R = env.batch_size[0], spec.robots.slots
        self.behaviors = [[self._make(BEHAVIORS[name], v_max, w_max) for _ in range(R)] for _ in range(B)]
        bins = torch.arange(ACTION_BINS)
        lin, ang = bin_speeds(spec, bins, bins)
        self.lin_speeds, self.ang_speeds = lin.numpy(), ang.numpy()
        self._static: list[tuple[np.ndarray, list, list, list] | None] = [None] * B
        if info == "lidar":
            if spec.lidar_bins != spec.lidar.beams:
                raise ValueError(f"info=lidar needs every beam (observation.lidar_bins null), got {spec.lidar_bins} bins")
            angles = np.arange(spec.lidar.beams) * (2 * math.pi / spec.lidar.beams)
            self.perception = [[ScanPerception(angles, spec.lidar.range_max, self.dt) for _ in range(R)] for _ in range(B)]

    def _make(self, kind: str, v_max: float, w_max: float):
        core, p = self.core, self.params
        b = core.Behavior.make_type(kind)
        b.kinematics = core.kinematics.TwoWheelsDifferentialDriveKinematics(
            max_speed=v_max + w_max * WHEEL_AXIS / 2, wheel_axis=WHEEL_AXIS, max_angular_speed=w_max,
            max_forward_speed=v_max, max_backward_speed=0.0,
        )
        b.radius = self.radius
        b.horizon = p.horizon
        b.safety_margin = p.safety_margin
        b.optimal_speed = v_max
        b.rotation_tau = p.rotation_tau
        if b.has("tau"):
            b.set("tau", p.tau)
        if b.has("time_horizon"):
            b.set("time_horizon", p.time_horizon)
        if b.has("aperture"):
            b.set("aperture", p.aperture)
        if b.has("effective_center"):
            b.set("effective_center", p.effective_center)
        return b

    def _static_obstacles(self, snap: dict[str, np.ndarray], i: int) -> tuple[list, list, list]:
        """Discs (cylinders), line segments (rectangle sides, walls) and standing neighbours
        (cylinders, rectangles' circumscribed discs) of arena ``i``, rebuilt only when its
        layout changes."""
        key = np.concatenate((snap["circ_pos"][i].ravel(), snap["box_pos"][i].ravel(), snap["arena_size"][i:i + 1]))
        cached = self._static[i]
        if cached is not None and np.array_equal(cached[0], key):
            return cached[1], cached[2], cached[3]
        core = self.core
        standing = [core.Neighbor(snap["circ_pos"][i, k], float(snap["circ_r"][i, k]))
                    for k in np.nonzero(snap["circ_active"][i])[0]]
        standing += [core.Neighbor(snap["box_pos"][i, k], float(np.linalg.norm(snap["box_half"][i, k])))
                     for k in np.nonzero(snap["box_active"][i])[0]]
        discs = [core.Disc(snap["circ_pos"][i, k], float(snap["circ_r"][i, k]))
                 for k in np.nonzero(snap["circ_active"][i])[0]]
        lines = []
        for k in np.nonzero(snap["box_active"][i])[0]:
            c, (hx, hy), yaw = snap["box_pos"][i, k], snap["box_half"][i, k], float(snap["box_yaw"][i, k])
            rot = np.array([[math.cos(yaw), -math.sin(yaw)], [math.sin(yaw), math.cos(yaw)]])
            corners = [c + rot @ np.array(q) for q in ((hx, hy), (-hx, hy), (-hx, -hy), (hx, -hy))]
            lines += [core.LineSegment(corners[j], corners[(j + 1) % 4]) for j in range(4)]
            discs += [core.Disc(q, CORNER_RADIUS) for q in corners]  # segments alone leave the corners open to HL
        L = float(snap["arena_size"][i])
        walls = [(0, 0), (L, 0), (L, L), (0, L)]
        lines += [core.LineSegment(np.array(walls[j], float), np.array(walls[(j + 1) % 4], float)) for j in range(4)]
        self._static[i] = (key, discs, lines, standing)
        return discs, lines, standing

    @torch.no_grad()
    def __call__(self, td: TensorDictBase) -> TensorDictBase:
        snap = {k: v.cpu().numpy() for k, v in self.env.snapshot().items()}
        target = assign_goals(td, "hungarian").numpy()
        driving = td["agents", "active"].squeeze(-1).cpu().numpy()
        twist = np.zeros((*target.shape, 2), dtype=np.float32)
        if self.info == "lidar":
            self._from_scans(td, snap, target, driving, twist)
        else:
            self._privileged(snap, target, driving, twist)
        lin, ang = nearest_bins(twist, self.lin_speeds, self.ang_speeds)
        td["agents", "action", "linear"] = torch.from_numpy(lin)
        td["agents", "action", "angular"] = torch.from_numpy(ang)
        if not self.quantize:
            td[TWIST_KEY] = torch.from_numpy(twist)
        return td

    def _drive(self, i: int, r: int, snap: dict, goal: np.ndarray, neighbors: list, discs: list, lines: list) -> tuple:
        """One behaviour's twist (forward m/s, rad/s) for robot ``r`` of arena ``i``."""
        core = self.core
        b = self.behaviors[i][r]
        yaw, cmd = float(snap["robot_yaw"][i, r]), snap["robot_cmd"][i, r]
        b.position, b.orientation = snap["robot_pos"][i, r], yaw
        b.velocity, b.angular_speed = np.array([math.cos(yaw), math.sin(yaw)]) * cmd[0], float(cmd[1])
        b.target = core.Target.Point(goal, tolerance=0.5 * float(snap["tolerance"][i]))
        state = b.environment_state
        state.neighbors, state.static_obstacles, state.line_obstacles = neighbors, discs, lines
        out = b.compute_cmd(self.dt)
        if out.frame != core.Frame.relative:
            out = b.to_frame(out, core.Frame.relative)
        return out.velocity[0], out.angular_speed

    def _from_scans(self, td: TensorDictBase, snap: dict, target: np.ndarray, driving: np.ndarray, twist: np.ndarray) -> None:
        core = self.core
        scans = td["agents", "observation", "lidar"][:, :, 0, 0].cpu().numpy()  # [B, R, beams] newest ranges
        fresh = snap["time"] < 0.5 * self.dt  # a new episode: forget the tracks
        for i in range(target.shape[0]):
            for r in np.nonzero(driving[i] & (target[i] >= 0))[0]:
                seen = self.perception[i][r]
                if fresh[i]:
                    seen.reset()
                points, movers = seen(scans[i, r], snap["robot_pos"][i, r], float(snap["robot_yaw"][i, r]))
                neighbors = [core.Neighbor(c, rad, v) for c, rad, v in movers]
                if self.name in NEIGHBOURS_ONLY:
                    neighbors += [core.Neighbor(q, CORNER_RADIUS) for q in points]
                    discs = []
                else:
                    discs = [core.Disc(q, CORNER_RADIUS) for q in points]
                twist[i, r] = self._drive(i, r, snap, snap["goal_pos"][i, target[i, r]], neighbors, discs, [])

    def _privileged(self, snap: dict, target: np.ndarray, driving: np.ndarray, twist: np.ndarray) -> None:
        core = self.core
        pos, yaw, cmd = snap["robot_pos"], snap["robot_yaw"], snap["robot_cmd"]
        vel = np.stack((np.cos(yaw), np.sin(yaw)), -1) * cmd[..., :1]  # [B, R, 2] world-frame velocity
        for i in range(target.shape[0]):
            todo = np.nonzero(driving[i] & (target[i] >= 0))[0]
            if todo.size == 0:
                continue
            discs, lines, standing = self._static_obstacles(snap, i)
            extra = standing if self.name in NEIGHBOURS_ONLY else []
            present = np.nonzero(snap["robot_active"][i])[0]
            movers = [core.Neighbor(snap["mov_pos"][i, k], float(snap["mov_r"][i, k]), snap["mov_vel"][i, k])
                      for k in np.nonzero(snap["mov_active"][i])[0]]
            robots = {int(r): core.Neighbor(pos[i, r], self.radius, vel[i, r], int(r) + 1) for r in present}
            for r in todo:
                neighbors = [n for k, n in robots.items() if k != r] + movers + extra
                twist[i, r] = self._drive(i, r, snap, snap["goal_pos"][i, target[i, r]], neighbors, discs, lines)
