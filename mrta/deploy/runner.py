"""The exported policy on a robot: raw inputs in ROS conventions in, a ``Twist`` out.

    from mrta.deploy import LaserScan, PolicyRunner
    runner = PolicyRunner("pretrained/mrta_full_task_actor.onnx", robot=0)
    v, w = runner.reset(scan, poses, goals)     # at the episode start: its first command
    v, w = runner.act(scan, poses, goals)       # then every control period (0.1 s)
    v, w = runner.act(scan, poses, goals, movers=tracks)  # a policy trained with observation.movers

``PolicyRunner`` builds exactly the observation the simulator gives the policy
(``mrta.envs.observation``): distance and bearing to every goal for every robot, their time
derivatives, the frame history, the lidar min-pooled to the policy's bins with its derivative,
the time since the start, the goal masks and "claimed" flags, for a policy trained with
``observation.movers`` the nearest tracked moving obstacles in the robot's frame, and for one
trained with ``observation.assignment`` the goal the team's minimum-total-distance matching gives
this robot (scipy). Goal claims are tracked from the
poses as the simulator does (a driving robot within ``goals.tolerance`` of an unclaimed goal
claims the nearest one and parks there); a parked robot gets ``(0, 0)``. A scenario with
``robots.stop_distance`` passes the linear command through the simulator's collision monitor,
one with ``robots.mover_shield`` through its mover shield first (reading ``movers``), one with
``robots.held_goal_margin`` through its held-goal keep-out before the shield, one with
``robots.stall_recovery`` through its stall recovery before all of them.

Only numpy, onnxruntime and (for ``observation.assignment``) scipy are imported (no torch). The scenario parameters the observation
needs (beams, ranges, bins, history, speed limits, tolerance, control period) come from the
ONNX file's ``mrta.scenario`` metadata, written by ``scripts/export.py format=onnx``.
"""

from __future__ import annotations

import json
import math
import numbers
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from mrta.deploy.tracks import ScanTracks


@dataclass
class LaserScan:
    """The fields of a ``sensor_msgs/LaserScan`` the policy reads. Reading ``k`` lies at angle
    ``angle_min + k * angle_increment`` (radians, counter-clockwise from the robot's heading;
    a negative increment is a clockwise scan). ``inf`` is no return, ``-inf`` too close, ``nan``
    invalid; the LDS-01 reports 0 for no return."""

    ranges: np.ndarray
    angle_min: float
    angle_increment: float
    range_min: float
    range_max: float


def wrap_angle(a: np.ndarray) -> np.ndarray:
    """Angles mapped to ``[-pi, pi)``."""
    return np.remainder(a + math.pi, 2 * math.pi) - math.pi


LAYER_KEYS = ("stall_recovery", "held_goal_margin", "mover_shield", "stop_distance")
"""The scenario's ``robots`` keys of the safety layers under the policy, in the order they act
(each off when null)."""


def without_layers(spec: dict[str, Any]) -> dict[str, Any]:
    """The scenario dict ``spec`` with its safety layers off: the network alone, as it trained."""
    return {**spec, "robots": {**spec["robots"], **dict.fromkeys(LAYER_KEYS), "mover_shield_tracks": "simulator"}}


def read_scenario(session) -> dict[str, Any]:
    """The ``mrta.scenario`` metadata of an exported actor's ``onnxruntime.InferenceSession``
    (a ``ScenarioSpec`` as a dict)."""
    raw = session.get_modelmeta().custom_metadata_map.get("mrta.scenario")
    if raw is None:
        raise ValueError("the ONNX file has no 'mrta.scenario' metadata: export it again with "
                         "scripts/export.py format=onnx, or pass scenario=")
    return json.loads(raw)


SCENARIO_SECTIONS = ("lidar", "robots", "goals", "observation", "episode", "moving_obstacles")
"""The scenario sections a runner reads (of the ``mrta.scenario`` metadata, or ``scenario=``)."""
ACTOR_INPUTS = ("goals", "others", "lidar", "time", "goal_mask", "other_mask", "goal_claimed")
"""The inputs of an actor written by ``scripts/export.py`` (``mrta.eval.export`` reads them here)."""
MOVER_INPUTS = ("movers", "mover_mask")
"""The inputs of an actor trained with ``observation.movers``, after ``ACTOR_INPUTS``."""
ASSIGNMENT_INPUT = "goal_assigned"
"""The input of an actor trained with ``observation.assignment``, after the mover inputs (if any)."""
RECURRENT_INPUT = "recurrent_state"
"""The extra input of a recurrent actor (``model.memory: gru | lstm``); it returns the next one."""


def open_actor(path: str | Path):
    """An ``onnxruntime.InferenceSession`` of an exported actor, or one line saying why not:
    ``FileNotFoundError``, or ``ValueError`` for a directory, a file onnxruntime cannot parse,
    or an ONNX model with other inputs."""
    import onnxruntime

    path = Path(path)
    if path.is_dir():
        raise ValueError(f"policy {path}: is a directory, not an ONNX file")
    if not path.is_file():
        raise FileNotFoundError(f"policy {path}: no such file")
    try:
        session = onnxruntime.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    except Exception as e:  # noqa: BLE001 - onnxruntime raises its own pybind exception types
        raise ValueError(f"policy {path}: not an ONNX model onnxruntime can load ({str(e).splitlines()[0][:200]})") from None
    names = tuple(i.name for i in session.get_inputs())
    known = [(*ACTOR_INPUTS, *m, *a, *r) for m in ((), MOVER_INPUTS) for a in ((), (ASSIGNMENT_INPUT,))
             for r in ((), (RECURRENT_INPUT,))]
    if names not in known:
        raise ValueError(f"policy {path}: not an mrta actor (inputs {list(names)}, expected {list(ACTOR_INPUTS)}"
                         f", then {list(MOVER_INPUTS)} for a policy with tracked movers, {ASSIGNMENT_INPUT!r} for"
                         f" one with the team's assignment and {RECURRENT_INPUT!r} for a recurrent one)")
    return session


def assigned_goals(dist: np.ndarray, robots: np.ndarray, goals: np.ndarray) -> np.ndarray:
    """``[R, G]`` one-hot of the goal each of the ``robots`` (``[R]`` mask) gets in a
    minimum-total-``dist`` matching to distinct ``goals`` (``[G]`` mask); a robot left without one
    has a zero row. The matching of ``mrta.envs.matching.assign_goals`` (the ``goal_assigned``
    observation), solved by ``scipy.optimize.linear_sum_assignment``: the same minimum, though
    of exactly equal-cost matchings (which measured poses do not give) it may pick another."""
    from scipy.optimize import linear_sum_assignment

    out = np.zeros(dist.shape, np.float32)
    r, g = np.flatnonzero(robots), np.flatnonzero(goals)
    if len(r) and len(g):
        rows, cols = linear_sum_assignment(dist[np.ix_(r, g)])
        out[r[rows], g[cols]] = 1.0
    return out


STALL_SECONDS, STALL_RADIUS = 2.0, 0.02
"""``mrta.envs.recovery``'s stall test (tests/test_deploy.py keeps them equal): this module imports no torch."""


class StallTurn:
    """One robot's ``mrta.envs.recovery.StallRecovery``: once the robot has stayed within
    ``STALL_RADIUS`` of one point for ``STALL_SECONDS`` while driving, ``seconds`` of turning in
    place at ``turn_rate`` towards the more open half of its scan replace its commands."""

    def __init__(self, seconds: float, turn_rate: float, dt: float) -> None:
        self.wait, self.turn, self.turn_rate = max(1, round(STALL_SECONDS / dt)), max(1, round(seconds / dt)), turn_rate
        self.reset(np.zeros(2))

    def reset(self, pos: np.ndarray) -> None:
        self.anchor, self.still, self.left, self.direction = np.array(pos, dtype=np.float64), 0, 0, 0.0

    def __call__(self, v: float, w: float, pos: np.ndarray, ranges: np.ndarray) -> tuple[float, float]:
        """This step's command of a driving robot at ``pos`` with the pooled scan ``ranges``."""
        if np.linalg.norm(pos - self.anchor) > STALL_RADIUS:
            self.anchor, self.still = np.array(pos, dtype=np.float64), 0
        else:
            self.still += 1
        left = self.left
        if self.still >= self.wait and left == 0:
            n = len(ranges)
            self.direction = 1.0 if ranges[1 : n // 2].sum() >= ranges[n // 2 + 1 :].sum() else -1.0
            left = self.turn
        if left > 0:
            self.still = 0  # the stall clock runs while the policy drives
        self.left = max(left - 1, 0)
        return (0.0, self.direction * self.turn_rate) if left > 0 else (v, w)


def monitor_speed(v: float, omega: float, ranges: np.ndarray, angles: np.ndarray, radius: float,
                  stop_distance: float, dt: float) -> float:
    """One robot's ``mrta.envs.actions.monitor_speed`` (the simulator's collision monitor):
    ``v`` capped so that the disc grown by ``stop_distance`` reaches no reading of ``ranges``
    (bearings ``angles``) within ``dt``, moving along the heading turned by ``omega * dt / 2``."""
    phi = angles - 0.5 * dt * omega
    sign = -1.0 if v < 0 else 1.0
    ahead, side = sign * ranges * np.cos(phi), ranges * np.sin(phi)
    rho = radius + stop_distance
    in_path = (ahead > 0) & (np.abs(side) < rho)
    travel = np.where(in_path, ahead - np.sqrt(np.clip(rho * rho - side * side, 0, None)), np.inf).min()
    limit = max(float(travel), 0.0) / dt
    return max(v, -limit) if v < 0 else min(v, limit)


def held_goal_speed(v: float, omega: float, dist: np.ndarray, bearing: np.ndarray, owner: np.ndarray, robot: int,
                    tolerance: float, margin: float, dt: float) -> float:
    """One robot's ``mrta.envs.actions.held_goal_speed`` (the simulator's held-goal keep-out):
    ``v`` capped so that the robot's centre stays ``margin`` outside ``tolerance`` of every goal
    another robot holds (``owner``, -1: free), from its distances ``dist`` and bearings
    ``bearing`` to the goals; goals it is already within ``tolerance`` of do not hold it back."""
    held = (owner >= 0) & (owner != robot) & (dist > tolerance)
    return monitor_speed(v, omega, np.where(held, dist, 0.0), bearing, tolerance, margin, dt)


class ShieldSettings(NamedTuple):
    """One robot's mover shield, from its scenario (``robots.mover_shield*``)."""

    horizon: float
    """Seconds a command is held and checked for (``robots.mover_shield``)."""
    margin: float
    """Free distance (m) to every mover a command must keep (``robots.mover_shield_margin``)."""
    radius: float
    """The robot's disc (m)."""
    v_max: float
    """The candidates' largest linear speed (m/s)."""
    w_max: float
    """Their largest turn rate (rad/s)."""
    dt: float
    """The control period (s)."""


def shield_command(v: float, w: float, pos: np.ndarray, yaw: float, tracks: np.ndarray, ranges: np.ndarray,
                   angles: np.ndarray, range_max: float, settings: ShieldSettings) -> tuple[float, float]:
    """One robot's ``mrta.envs.shield.shield`` (the simulator's mover shield): ``(v, w)`` unless
    holding it for ``settings.horizon`` s brings the disc within ``settings.margin`` of a tracked
    mover ``tracks`` ``[n, 5]`` (x, y, vx, vy, radius) going straight on, else the candidate (the
    command, then speeds ``{-1, -1/2, 0, 1/2, 1}`` times ``v_max`` by ``w_max``) keeping the
    largest clearance from the movers and the returns of ``ranges`` (bearings ``angles``, up to
    ``range_max``) held still."""
    if len(tracks) == 0:
        return v, w
    horizon, margin, radius, v_max, w_max, dt = settings
    steps = max(1, round(horizon / dt))
    f = np.array([-1.0, -0.5, 0.0, 0.5, 1.0])
    grid = np.stack(np.meshgrid(f * v_max, f * w_max, indexing="ij"), -1).reshape(-1, 2)
    cand = np.concatenate((np.array([[v, w]]), grid))  # [1 + K, 2], the command first
    t = np.arange(steps)
    heading = yaw + cand[:, 1:] * (dt * (t + 0.5))  # [1 + K, T], mid-period
    step = cand[:, :1] * dt
    p = pos + np.stack((np.cumsum(step * np.cos(heading), 1), np.cumsum(step * np.sin(heading), 1)), -1)
    m = tracks[:, None, :2] + tracks[:, None, 2:4] * (dt * (t + 1))[None, :, None]  # [n, T, 2]
    gap = np.linalg.norm(p[:, :, None] - m.transpose(1, 0, 2)[None], axis=-1) - tracks[:, 4] - radius
    to_movers = gap.min(axis=(1, 2))
    if to_movers[0] >= margin:
        return v, w
    seen = (ranges > 0) & (ranges < range_max - 1e-4)
    b = yaw + angles[seen]
    points = pos + ranges[seen, None] * np.stack((np.cos(b), np.sin(b)), -1)  # [L', 2]
    to_scan = (np.linalg.norm(p[:, :, None] - points[None, None], axis=-1).min(axis=(1, 2)) - radius
               if len(points) else np.full(len(cand), np.inf))
    best = int(np.argmax(np.minimum(to_movers, to_scan)))  # ties: the command itself first
    return float(cand[best, 0]), float(cand[best, 1])


def _rows(name: str, value, width: int, fields: str) -> np.ndarray:
    """``value`` as ``[n, width]`` float64 of finite numbers (one row ``[width]`` reads as ``[1,
    width]``), or ``ValueError`` naming ``name``: a transposed or flattened array is refused, not
    reinterpreted."""
    try:
        a = np.asarray(value, np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be [n, {width}] numbers {fields}, got {value!r}") from None
    if a.ndim == 1 and a.shape[0] == width:
        a = a[None]
    if a.ndim != 2 or a.shape[1] != width:
        raise ValueError(f"{name} must be [n, {width}] {fields}, got shape {list(a.shape)}")
    if not np.isfinite(a).all():
        raise ValueError(f"{name} must be finite, got {a.tolist()}")
    return a


class ScanResampler:
    """A scan of any beam count and angle convention to the policy's beams (nearest reading by
    angle, then min-pooled to its bins), with ROS range conventions mapped to the simulator's:
    no return (``inf``, ``nan``, 0, above the scan's ``range_max``) reads ``range_max``, too
    close (``-inf``, below ``range_min``) reads ``range_min``. Policy beams that no reading
    covers (a scan narrower than 360 degrees) read ``range_max``."""

    def __init__(self, beams: int, bins: int, range_min: float, range_max: float) -> None:
        if beams % bins:
            raise ValueError(f"lidar bins {bins} must divide the beams {beams}")
        self.beams, self.bins, self.range_min, self.range_max = beams, bins, range_min, range_max
        self.angles = np.arange(beams) * (2 * math.pi / beams)
        self._layout: tuple[int, float, float] | None = None
        self._index = self._covered = None

    def _indices(self, n: int, angle_min: float, inc: float) -> None:
        if self._layout == (n, angle_min, inc):
            return
        if n == 0 or not math.isfinite(inc) or inc == 0:
            raise ValueError(f"scan needs readings and a non-zero angle_increment, got {n} readings, increment {inc}")
        read = angle_min + np.arange(n) * inc
        gap = np.abs(wrap_angle(self.angles[:, None] - read[None, :]))  # [beams, n]
        self._index = gap.argmin(1)
        self._covered = gap[np.arange(self.beams), self._index] <= abs(inc) / 2 + 1e-9
        self._layout = (n, angle_min, inc)

    def __call__(self, scan: LaserScan) -> np.ndarray:
        """``[bins]`` float32 readings in ``[range_min, range_max]``."""
        if not all(hasattr(scan, k) for k in ("ranges", "angle_min", "angle_increment", "range_min", "range_max")):
            raise ValueError(f"scan must be a LaserScan (ranges, angle_min, angle_increment, range_min, range_max), "
                             f"got {type(scan).__name__}")
        r = np.asarray(scan.ranges, dtype=np.float64)
        if r.ndim != 1:
            raise ValueError(f"scan.ranges must be one reading per beam ([n]), got shape {list(r.shape)}")
        self._indices(r.size, float(scan.angle_min), float(scan.angle_increment))
        close = (r == -np.inf) | ((r > 0) & (r < scan.range_min))
        none = ~np.isfinite(r) & ~close | (r <= 0) & ~close | (r > scan.range_max)
        r = np.where(close, self.range_min, np.where(none, self.range_max, r))
        beams = np.where(self._covered, r[self._index], self.range_max).clip(self.range_min, self.range_max)
        return beams.reshape(self.bins, -1).min(1).astype(np.float32)


class PolicyRunner:
    """One robot's exported actor with the observation state it needs between calls.

    Args:
        onnx_path: an actor written by ``scripts/export.py format=onnx``.
        robot: this robot's slot among the poses passed to ``reset`` and ``act``.
        scenario: the scenario dict instead of the file's ``mrta.scenario`` metadata (which
            carries the checkpoint's ``env.deploy`` layers; the layer keys null: the network alone).
        stop_distance: a collision-monitor margin (m, > 0) instead of the scenario's
            ``robots.stop_distance`` (None: the scenario's).
        mover_shield: a mover-shield horizon (s, > 0) instead of the scenario's
            ``robots.mover_shield`` (None: the scenario's); on the simulator's tracks ``act`` then
            needs the tracked ``movers``.
        stall_recovery: a stall-recovery turn time (s, > 0) instead of the scenario's
            ``robots.stall_recovery`` (None: the scenario's).
        held_goal_margin: a held-goal keep-out margin (m, > 0) instead of the scenario's
            ``robots.held_goal_margin`` (None: the scenario's).
        mover_shield_tracks: ``"scan"``: the mover shield reads the robot's own tracks from its
            scans (``mrta.deploy.tracks.ScanTracks``) and ``act`` needs no ``movers`` for it;
            ``"simulator"``: it reads ``movers``. None: the scenario's ``robots.mover_shield_tracks``.
    """

    def __init__(self, onnx_path: str | Path, robot: int = 0, *, scenario: dict[str, Any] | None = None,
                 stop_distance: float | None = None, mover_shield: float | None = None,
                 stall_recovery: float | None = None, held_goal_margin: float | None = None,
                 mover_shield_tracks: str | None = None) -> None:
        self.session = open_actor(onnx_path)
        self.spec = scenario if scenario is not None else read_scenario(self.session)
        sections = self.spec if isinstance(self.spec, dict) else {}
        missing = [k for k in SCENARIO_SECTIONS if not isinstance(sections.get(k), dict)]
        if missing:
            raise ValueError(f"scenario has no {missing[0]!r} section: pass a scenario as a dict (mrta.config.to_dict "
                             "of a ScenarioSpec), or leave it out to read the ONNX file's")
        shapes = {i.name: i.shape for i in self.session.get_inputs()}
        H, _, G = shapes["goals"][-3:]
        self.H, self.G, self.R, self.L = int(H), int(G), int(shapes["others"][-3]) + 1, int(shapes["lidar"][-1])
        if isinstance(robot, bool) or not isinstance(robot, numbers.Integral) or not 0 <= robot < self.R:
            raise ValueError(f"robot must be a slot in [0, {self.R}), got {robot!r}")
        robot = int(robot)
        self.robot = robot
        lid = self.spec["lidar"]
        self.resample = ScanResampler(int(lid["beams"]), self.L, float(lid["range_min"]), float(lid["range_max"]))
        self.dt = float(self.spec["episode"]["control_period"])
        self.tolerance = float(self.spec["goals"]["tolerance"])
        self.claimed_flags = bool(self.spec["observation"]["claimed_flags"])
        self.hide_claimed = bool(self.spec["observation"]["hide_claimed"])
        r = self.spec["robots"]
        self.v_max, self.w_max = float(r["max_linear_speed"]), float(r["max_angular_speed"])
        self.v_rev = self.v_max if r.get("max_reverse_speed") is None else float(r["max_reverse_speed"])
        if stop_distance is not None and not (math.isfinite(stop_distance) and stop_distance > 0):
            raise ValueError(f"stop_distance must be > 0 (m) and finite, got {stop_distance}")
        self.radius = float(r["radius"])
        stop = r.get("stop_distance") if stop_distance is None else stop_distance
        self.stop_distance = None if stop is None else float(stop)
        """The collision monitor's disc and margin (``robots.stop_distance``; None: off)."""
        if mover_shield is not None and not (math.isfinite(mover_shield) and mover_shield > 0):
            raise ValueError(f"mover_shield must be a horizon > 0 (s) and finite, got {mover_shield}")
        shield = r.get("mover_shield") if mover_shield is None else mover_shield
        self.shield_settings = None if shield is None else ShieldSettings(
            float(shield), float(r.get("mover_shield_margin", 0.05)), float(r["radius"]), self.v_max, self.w_max, self.dt)
        """The mover shield's horizon (``robots.mover_shield``) and everything else it reads besides
        the step's inputs; None: off."""
        source = r.get("mover_shield_tracks", "simulator") if mover_shield_tracks is None else mover_shield_tracks
        if source not in ("simulator", "scan"):
            raise ValueError(f"mover_shield_tracks must be simulator or scan, got {source!r}")
        self.own_tracks: ScanTracks | None = None
        """The robot's own tracks for the shield (``mover_shield_tracks: scan``; None: ``movers``)."""
        if stall_recovery is not None and not (math.isfinite(stall_recovery) and stall_recovery > 0):
            raise ValueError(f"stall_recovery must be a turn time > 0 (s), got {stall_recovery}")
        turn = r.get("stall_recovery") if stall_recovery is None else stall_recovery
        self.recovery = None if turn is None else StallTurn(float(turn), 0.5 * self.w_max, self.dt)
        """The stall recovery (``robots.stall_recovery``; None: off)."""
        if held_goal_margin is not None and not (math.isfinite(held_goal_margin) and held_goal_margin > 0):
            raise ValueError(f"held_goal_margin must be a margin > 0 (m), got {held_goal_margin}")
        held = r.get("held_goal_margin") if held_goal_margin is None else held_goal_margin
        self.held_goal_margin = None if held is None else float(held)
        """The held-goal keep-out's margin (``robots.held_goal_margin``; None: off)."""
        self.scan_angles = self.resample.angles.reshape(self.L, -1).mean(1)
        """Bearings of the pooled readings the monitor reads."""
        if self.shield_settings is not None and source == "scan":
            self.own_tracks = ScanTracks(float(self.spec["moving_obstacles"]["radius"]), self.scan_angles,
                                         float(lid["range_max"]), self.dt)
        self.bins = int(self.session.get_modelmeta().custom_metadata_map.get("mrta.action_bins", 17))
        self.perm = (np.arange(self.R)[:, None] + np.arange(1, self.R)) % self.R  # others of robot i: i+1, i+2, ...
        self.steps = 0
        self.last_observation: dict[str, np.ndarray] | None = None
        state = shapes.get(RECURRENT_INPUT)
        self.state_shape = None if state is None else tuple(int(n) for n in state[-3:])
        """A recurrent actor's state per robot ``[S, 1, width]`` (None: feed-forward)."""
        self.state: np.ndarray | None = None
        self.tracked = int(shapes["movers"][-2]) if "movers" in shapes else 0
        """Tracked moving obstacles the policy reads (``observation.movers``; 0: none)."""
        self.reach = float(lid["range_max"])
        self.assignment = ASSIGNMENT_INPUT in shapes
        """Whether the policy reads the team matching's goal (``observation.assignment``)."""

    @property
    def mover_shield(self) -> float | None:
        """The mover shield's horizon (s; ``robots.mover_shield``), None: off."""
        return None if self.shield_settings is None else self.shield_settings.horizon

    # -- inputs -------------------------------------------------------------------------------
    def _team(self, poses: np.ndarray, goals: np.ndarray) -> tuple[np.ndarray, ...]:
        """Poses ``[R, 3]``, goals ``[G, 2]`` padded to the slots, and which slots are used."""
        poses, goals = _rows("poses", poses, 3, "(x, y, yaw)"), _rows("goals", goals, 2, "(x, y)")
        n, m = len(poses), len(goals)
        if not self.robot < n <= self.R:
            raise ValueError(f"poses must hold 1 to {self.R} robots including this one (slot {self.robot}), got {n}")
        if not 1 <= m <= self.G:
            raise ValueError(f"goals must hold 1 to {self.G} goals, got {m}")
        pos, yaw = np.full((self.R, 2), -100.0), np.zeros(self.R)
        pos[:n], yaw[:n] = poses[:, :2], poses[:, 2]
        gpos = np.full((self.G, 2), -100.0)
        gpos[:m] = goals
        return pos, yaw, gpos, np.arange(self.R) < n, np.arange(self.G) < m

    def _polar(self, pos: np.ndarray, yaw: np.ndarray, gpos: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        d = gpos[None, :, :] - pos[:, None, :]  # [R, G, 2]
        return np.linalg.norm(d, axis=-1), wrap_angle(np.arctan2(d[..., 1], d[..., 0]) - yaw[:, None])

    @property
    def reads_tracks(self) -> bool:
        """Whether ``act`` needs ``movers=``: the policy reads tracks, or the mover shield does."""
        return self.tracked > 0 or (self.shield_settings is not None and self.own_tracks is None)

    def _movers(self, pos: np.ndarray, yaw: np.ndarray, movers: np.ndarray | None,
                age: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
        """``[K, 4]`` features and ``[K]`` mask of the tracked movers ``[n, 5]`` (x, y, vx, vy,
        radius in the poses' frame), measured ``age`` seconds before the scan and brought forward
        by it at their velocities, as ``mrta.envs.observation.tracked_movers`` computes them."""
        K = self.tracked
        feat, mask = np.zeros((K, 4)), np.zeros(K, dtype=bool)
        self.tracks = np.zeros((0, 5))
        if not self.reads_tracks:
            return feat, mask
        if movers is None:
            needs = (f"this policy reads {K} tracked moving obstacles (observation.movers)" if K
                     else "the mover shield (mover_shield) reads the tracked moving obstacles")
            raise ValueError(f"{needs}: pass movers=[n, 5] (x, y, vx, vy, radius; n may be 0)")
        tracks = np.asarray(movers, np.float64)
        if tracks.ndim != 2 or tracks.shape[1] != 5:
            raise ValueError(f"movers must be [n, 5] (x, y, vx, vy, radius), got shape {list(tracks.shape)}")
        if not (math.isfinite(age) and age >= 0):
            raise ValueError(f"movers_age must be >= 0 (s), got {age}")
        if age:
            tracks = np.concatenate((tracks[:, :2] + age * tracks[:, 2:4], tracks[:, 2:]), axis=1)
        self.tracks = tracks
        if K == 0:
            return feat, mask
        rel = tracks[:, :2] - pos[self.robot]
        dist = np.linalg.norm(rel, axis=-1)
        seen = np.flatnonzero(dist - tracks[:, 4] <= self.reach)
        near = seen[np.argsort(dist[seen], kind="stable")][:K]
        c, s = math.cos(yaw[self.robot]), math.sin(yaw[self.robot])
        rot = np.array([[c, s], [-s, c]])  # world vectors into the robot's frame
        feat[: len(near)] = np.concatenate((rel[near] @ rot.T, tracks[near, 2:4] @ rot.T), axis=-1)
        mask[: len(near)] = True
        return feat, mask

    # -- episode ------------------------------------------------------------------------------
    def reset(self, scan: LaserScan, poses: np.ndarray, goals: np.ndarray, movers: np.ndarray | None = None,
              movers_age: float = 0.0) -> tuple[float, float]:
        """Start an episode (the history is filled with this first frame, derivatives 0) and
        return its first command, as ``act``."""
        pos, yaw, gpos, ract, gact = self._team(poses, goals)
        self.mover_obs = self._movers(pos, yaw, movers, movers_age)
        self.pose = pos[self.robot], float(yaw[self.robot])
        dist, bearing = self._polar(pos, yaw, gpos)
        valid = ract[:, None] & gact[None, :]
        self.owner = np.full(self.G, -1)
        self.done = np.zeros(self.R, dtype=bool)
        self.dist, self.bearing = dist, bearing
        self.lidar = self.resample(scan)
        if self.own_tracks is not None:
            self.own_tracks.reset()
            self.tracks = self.own_tracks(*self.pose, self.lidar, pos[ract])
        frame = np.stack((dist, bearing, np.zeros_like(dist), np.zeros_like(dist)), axis=1) * valid[:, None, :]
        self.goals_h = np.repeat(frame[:, None], self.H, axis=1)  # [R, H, 4, G]
        self.scan_h = np.repeat(np.stack((self.lidar, np.zeros_like(self.lidar)))[None], self.H, axis=0)  # [H, 2, L]
        self.ract, self.gact = ract, gact
        self.steps = 0
        if self.recovery is not None:
            self.recovery.reset(self.pose[0])
        if self.state_shape is not None:
            self.state = np.zeros((1, *self.state_shape), np.float32)  # an episode starts from zero
        self.last_observation = self._observation(0.0)
        return self._command()

    def _claim(self, dist: np.ndarray) -> None:
        """The simulator's rule: each driving robot claims the nearest unclaimed goal within
        tolerance; of two robots reaching one goal together the closer (then the lower slot) wins."""
        within = (dist <= self.tolerance) & self.gact[None, :] & (self.ract & ~self.done)[:, None]
        free = within & (self.owner < 0)[None, :]
        choice = np.where(free, dist, np.inf).argmin(1)
        wants = free.any(1)
        for g in np.unique(choice[wants]):
            rivals = np.flatnonzero(wants & (choice == g))
            winner = rivals[np.argmin(dist[rivals, g])]  # argmin keeps the lowest slot on ties
            self.owner[g] = winner
            self.done[winner] = True

    def act(self, scan: LaserScan, poses: np.ndarray, goals: np.ndarray, t: float | None = None,
            movers: np.ndarray | None = None, movers_age: float = 0.0) -> tuple[float, float]:
        """The command after the previous one ran for a control period: ``(linear m/s, angular
        rad/s)``. ``poses`` ``[n, 3]`` (x, y, yaw) of the team in a common frame, this robot at
        slot ``robot``; ``goals`` ``[m, 2]``; ``t`` seconds since the episode started (by
        default control periods counted since ``reset``); ``movers`` ``[n, 5]`` the tracked
        moving obstacles (x, y, vx, vy, radius in the poses' frame), required by a policy
        trained with ``observation.movers`` or a mover shield and ignored by others;
        ``movers_age`` how many seconds before the scan they were measured (a tracker's stamp):
        they are brought forward by it (the simulator's ``robots.mover_shield_delay``)."""
        if self.last_observation is None:
            raise RuntimeError("call reset() at the episode start before act()")
        if t is not None and not (math.isfinite(t) and t >= 0):
            raise ValueError(f"t must be the seconds since the episode started (>= 0), got {t!r}")
        pos, yaw, gpos, ract, gact = self._team(poses, goals)
        if not (np.array_equal(ract, self.ract) and np.array_equal(gact, self.gact)):
            raise ValueError("the number of robots and goals is fixed for an episode: call reset() to change it")
        self.steps += 1
        self.mover_obs = self._movers(pos, yaw, movers, movers_age)
        self.pose = pos[self.robot], float(yaw[self.robot])
        dist, bearing = self._polar(pos, yaw, gpos)
        self._claim(dist)
        valid = ract[:, None] & gact[None, :]
        ddist = (dist - self.dist) / self.dt
        dbear = wrap_angle(bearing - self.bearing) / self.dt
        self.dist, self.bearing = dist, bearing
        lid = self.resample(scan)
        dlid = (lid - self.lidar) / self.dt
        self.lidar = lid
        if self.own_tracks is not None:
            self.tracks = self.own_tracks(*self.pose, lid, pos[ract])
        frame = np.stack((dist, bearing, ddist, dbear), axis=1) * valid[:, None, :]
        self.goals_h = np.concatenate((frame[:, None], self.goals_h[:, :-1]), axis=1)
        self.scan_h = np.concatenate((np.stack((lid, dlid))[None], self.scan_h[:-1]), axis=0)
        self.last_observation = self._observation(self.steps * self.dt if t is None else float(t))
        return self._command()

    def _command(self) -> tuple[float, float]:
        """The policy's twist for the current observation; ``(0, 0)`` once this robot parked."""
        if self.done[self.robot]:
            return 0.0, 0.0
        v, w = self.twist(*self._policy(self.last_observation))
        if self.recovery is not None:  # the simulator's recovery, before its shield and monitor
            v, w = self.recovery(v, w, self.pose[0], self.lidar)
        if self.held_goal_margin is not None:  # the simulator's keep-out, before its shield
            i = self.robot
            v = held_goal_speed(v, w, self.dist[i], self.bearing[i], self.owner, i, self.tolerance,
                                self.held_goal_margin, self.dt)
        if self.shield_settings is not None:  # the simulator's shield, before its monitor
            v, w = shield_command(v, w, *self.pose, self.tracks, self.lidar, self.scan_angles, self.resample.range_max,
                                  self.shield_settings)
        if self.stop_distance is not None:  # the simulator's monitor on the scan the policy just read
            v = monitor_speed(v, w, self.lidar, self.scan_angles, self.radius, self.stop_distance, self.dt)
        return v, w

    # -- observation and policy -----------------------------------------------------------------
    def _observation(self, t: float) -> dict[str, np.ndarray]:
        i = self.robot
        goal_mask = self.gact.copy()
        if self.hide_claimed:
            goal_mask &= (self.owner < 0) | (self.owner == i)
        other_mask = self.ract[self.perm[i]]
        others = self.goals_h[self.perm[i]] * other_mask[:, None, None, None]  # [R-1, H, 4, G]
        obs = {
            "goals": self.goals_h[i].astype(np.float32),
            "others": others.transpose(1, 0, 2, 3).astype(np.float32),
            "lidar": self.scan_h.astype(np.float32),
            "time": np.array([t], dtype=np.float32),
            "goal_mask": goal_mask,
            "other_mask": other_mask,
            "goal_claimed": ((self.owner >= 0) & goal_mask).astype(np.float32),
            "movers": self.mover_obs[0].astype(np.float32),
            "mover_mask": self.mover_obs[1],
        }
        if self.assignment:
            obs[ASSIGNMENT_INPUT] = assigned_goals(self.dist, self.ract & ~self.done, self.gact & (self.owner < 0))[i]
        return obs

    def _policy(self, obs: dict[str, np.ndarray]) -> tuple[int, int]:
        names = (*ACTOR_INPUTS, *(MOVER_INPUTS if self.tracked else ()), *((ASSIGNMENT_INPUT,) if self.assignment else ()))
        feeds = {name: obs[name][None] for name in names}
        if self.state is None:
            lin, ang = self.session.run(None, feeds)
        else:  # the state moves on with every command the policy gives
            lin, ang, self.state = self.session.run(None, {**feeds, RECURRENT_INPUT: self.state})
        return int(lin.reshape(-1)[0]), int(ang.reshape(-1)[0])

    def twist(self, linear_bin: int, angular_bin: int) -> tuple[float, float]:
        """The bins as velocities, as the simulator maps them (``mrta.envs.bin_speeds``)."""
        unit = lambda k: k * (2.0 / (self.bins - 1)) - 1.0  # noqa: E731
        v = 0.5 * (self.v_max + self.v_rev) * unit(linear_bin) + 0.5 * (self.v_max - self.v_rev)
        return float(v), float(unit(angular_bin) * self.w_max)
