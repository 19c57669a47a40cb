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

Commands go through the same 17 x 17 action bins as the learned policy (the nearest bin of each
head) unless ``quantize=False``, which sends the twist itself (``TWIST_KEY``) to measure what
the bins cost. Parameters (``NavgroundParams``) were tuned on validation episodes
(docs/results.md); the chosen values are the defaults here and in ``EvalConfig``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np
import torch
from tensordict import TensorDictBase

from mrta.envs.env import ACTION_BINS, TWIST_KEY, MultiRobotEnv, bin_speeds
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


class MissingExtraError(ImportError):
    """navground is not installed."""


def _navground():
    try:
        import navground.core as core
    except ImportError as e:
        raise MissingExtraError(
            "policy=orca|hl|hrvo needs navground: pip install 'mrta[baselines]' (or pip install navground)"
        ) from e
    return core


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


class NavgroundPolicy:
    """Hungarian assignment + one navground behaviour per robot, as a ``td -> td`` callable.

    Reads the true world state from ``env.snapshot()`` (``info="privileged"``), so it is bound
    to one environment.
    """

    def __init__(self, env: MultiRobotEnv, name: Literal["orca", "hl", "hrvo"], *,
                 info: Literal["privileged"] = "privileged", quantize: bool = True,
                 params: NavgroundParams | None = None) -> None:
        if name not in BEHAVIORS:
            raise ValueError(f"unknown navground baseline {name!r}: {sorted(BEHAVIORS)}")
        if info != "privileged":
            raise ValueError(f"info={info!r}: only 'privileged' is implemented")
        core = _navground()
        self.core, self.env, self.name, self.quantize = core, env, name, quantize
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
        core = self.core
        snap = {k: v.cpu().numpy() for k, v in self.env.snapshot().items()}
        target = assign_goals(td, "hungarian").numpy()
        driving = td["agents", "active"].squeeze(-1).cpu().numpy()
        B, R = target.shape
        twist = np.zeros((B, R, 2), dtype=np.float32)
        pos, yaw, cmd = snap["robot_pos"], snap["robot_yaw"], snap["robot_cmd"]
        heading = np.stack((np.cos(yaw), np.sin(yaw)), -1)
        vel = heading * cmd[..., :1]  # [B, R, 2] world-frame velocity of the last step
        for i in range(B):
            todo = np.nonzero(driving[i] & (target[i] >= 0))[0]
            if todo.size == 0:
                continue
            discs, lines, standing = self._static_obstacles(snap, i)
            extra = standing if self.name in NEIGHBOURS_ONLY else []
            present = np.nonzero(snap["robot_active"][i])[0]
            movers = [core.Neighbor(snap["mov_pos"][i, k], float(snap["mov_r"][i, k]), snap["mov_vel"][i, k])
                      for k in np.nonzero(snap["mov_active"][i])[0]]
            robots = {int(r): core.Neighbor(pos[i, r], self.radius, vel[i, r], int(r) + 1) for r in present}
            tol = float(snap["tolerance"][i])
            for r in todo:
                b = self.behaviors[i][r]
                b.position, b.orientation = pos[i, r], float(yaw[i, r])
                b.velocity, b.angular_speed = vel[i, r], float(cmd[i, r, 1])
                b.target = core.Target.Point(snap["goal_pos"][i, target[i, r]], tolerance=0.5 * tol)
                state = b.environment_state
                state.neighbors = [n for k, n in robots.items() if k != r] + movers + extra
                state.static_obstacles = discs
                state.line_obstacles = lines
                out = b.compute_cmd(self.dt)
                if out.frame != core.Frame.relative:
                    out = b.to_frame(out, core.Frame.relative)
                twist[i, r] = (out.velocity[0], out.angular_speed)
        lin, ang = nearest_bins(twist, self.lin_speeds, self.ang_speeds)
        td["agents", "action", "linear"] = torch.from_numpy(lin)
        td["agents", "action", "angular"] = torch.from_numpy(ang)
        if not self.quantize:
            td[TWIST_KEY] = torch.from_numpy(twist)
        return td
