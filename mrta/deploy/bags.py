"""ROS 1 and ROS 2 bags without ROS (``rosbags``): what the policy would have commanded.

``replay(bag, policy, out)`` reads every robot's ``<ns>/scan`` (``sensor_msgs/LaserScan``) and
``<ns>/odom`` (``nav_msgs/Odometry``, poses in one frame shared by the team, e.g. from a
localisation node), the goals from ``/goals`` (``geometry_msgs/PoseArray``, its first message)
or the ``goals`` argument, and, for a policy trained with ``observation.movers``, the moving
obstacles' tracks from ``<ns>/tracked_obstacles`` (``obstacle_detector/Obstacles``, the message
of the ``obstacle_detector`` package's lidar tracker, in the odometry frame); it runs one
``PolicyRunner`` per robot every control period from the first scan on and writes the commands
as ``<ns>/cmd_vel`` (``geometry_msgs/Twist``) into a new bag of the same kind (a ``.bag`` file
for ROS 1, a directory for ROS 2).

``BagWriter`` writes these message types from numpy values (the tests record simulator
episodes with it). numpy, onnxruntime and rosbags only.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from mrta.deploy.runner import LaserScan, PolicyRunner, open_actor

SCAN, ODOM, TWIST, POSES = ("sensor_msgs/msg/LaserScan", "nav_msgs/msg/Odometry", "geometry_msgs/msg/Twist",
                            "geometry_msgs/msg/PoseArray")
TRACKS = "obstacle_detector/msg/Obstacles"
TRACK_TYPES = {
    "obstacle_detector/msg/CircleObstacle": "geometry_msgs/Point center\ngeometry_msgs/Vector3 velocity\n"
                                            "float64 radius\nfloat64 true_radius\n",
    "obstacle_detector/msg/SegmentObstacle": "geometry_msgs/Point first_point\ngeometry_msgs/Point last_point\n",
    TRACKS: "std_msgs/Header header\nobstacle_detector/SegmentObstacle[] segments\n"
            "obstacle_detector/CircleObstacle[] circles\n",
}
"""The message definitions of github.com/tysik/obstacle_detector (its tracker node publishes
``tracked_obstacles``), registered with rosbags so that bags which do not embed them read and
write without the ROS package."""


def is_ros1(path: str | Path) -> bool:
    """ROS 1 bags are ``.bag`` files; ROS 2 bags are directories."""
    return str(path).endswith(".bag")


def topic(ns: str, name: str) -> str:
    """``name`` in the namespace ``ns``; an absolute ``name`` (``/...``) is shared by the team."""
    if name.startswith("/"):
        return name
    return f"/{ns.strip('/')}/{name}" if ns.strip("/") else f"/{name}"


def typestore(ros1: bool):
    """rosbags' ROS 1 (Noetic) or ROS 2 (Humble) types, with ``TRACK_TYPES``."""
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    store = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
    types: dict = {}
    for name, text in TRACK_TYPES.items():
        types.update(get_types_from_msg(text, name))
    store.register(types)
    return store


def scan_of(msg) -> LaserScan:
    """The ``LaserScan`` the runner reads from a ``sensor_msgs/LaserScan`` message."""
    return LaserScan(np.asarray(msg.ranges), msg.angle_min, msg.angle_increment, msg.range_min, msg.range_max)


def pose_of(msg) -> tuple[float, float, float]:
    """``(x, y, yaw)`` of a ``nav_msgs/Odometry`` message."""
    p = msg.pose.pose
    return p.position.x, p.position.y, yaw_of(p.orientation)


def goals_of(msg) -> np.ndarray:
    """``[m, 2]`` goal positions of a ``geometry_msgs/PoseArray`` message."""
    return np.array([[p.position.x, p.position.y] for p in msg.poses], np.float64).reshape(-1, 2)


def tracks_of(msg) -> np.ndarray:
    """``[n, 5]`` (x, y, vx, vy, radius) of the circles of an ``obstacle_detector/Obstacles``
    message, as ``PolicyRunner.act(movers=)`` takes them; the radius is ``true_radius`` (the
    measured one, without the tracker's safety margin)."""
    circles = getattr(msg, "circles", None)
    if circles is None:
        raise ValueError(f"tracks: a {type(msg).__name__} message has no circles (expected {TRACKS})")
    return np.array([(c.center.x, c.center.y, c.velocity.x, c.velocity.y, c.true_radius) for c in circles],
                    np.float64).reshape(-1, 5)


class BagWriter:
    """A new bag at ``path`` (refused if it exists) with typed writes from numpy values."""

    def __init__(self, path: str | Path) -> None:
        self.path, self.ros1 = Path(path), is_ros1(path)
        if self.path.exists():
            raise FileExistsError(f"{self.path} exists: choose another output")
        self.store = typestore(self.ros1)
        if self.ros1:
            from rosbags.rosbag1 import Writer
            self.writer = Writer(self.path)
        else:
            from rosbags.rosbag2 import Writer
            self.writer = Writer(self.path, version=8)
        self.connections: dict[str, object] = {}

    def __enter__(self) -> BagWriter:
        self.writer.open()
        return self

    def __exit__(self, *exc) -> None:
        self.writer.close()

    def _t(self, name: str):
        return self.store.types[name]

    def _header(self, stamp_ns: int, frame: str):
        time = self._t("builtin_interfaces/msg/Time")(sec=stamp_ns // 10**9, nanosec=stamp_ns % 10**9)
        extra = {"seq": 0} if self.ros1 else {}
        return self._t("std_msgs/msg/Header")(**extra, stamp=time, frame_id=frame)

    def _pose(self, x: float, y: float, yaw: float):
        P = self._t("geometry_msgs/msg/Pose")
        return P(position=self._t("geometry_msgs/msg/Point")(x=float(x), y=float(y), z=0.0),
                 orientation=self._t("geometry_msgs/msg/Quaternion")(x=0.0, y=0.0, z=math.sin(yaw / 2), w=math.cos(yaw / 2)))

    def _vec(self, x: float, y: float, z: float):
        return self._t("geometry_msgs/msg/Vector3")(x=float(x), y=float(y), z=float(z))

    def write(self, name: str, msgtype: str, stamp_ns: int, msg) -> None:
        if name not in self.connections:
            self.connections[name] = self.writer.add_connection(name, msgtype, typestore=self.store)
        data = self.store.serialize_ros1(msg, msgtype) if self.ros1 else self.store.serialize_cdr(msg, msgtype)
        self.writer.write(self.connections[name], stamp_ns, data)

    def scan(self, name: str, stamp_ns: int, scan: LaserScan, frame: str = "base_scan") -> None:
        r = np.asarray(scan.ranges, np.float32)
        msg = self._t(SCAN)(header=self._header(stamp_ns, frame), angle_min=float(scan.angle_min),
                             angle_max=float(scan.angle_min + (len(r) - 1) * scan.angle_increment),
                             angle_increment=float(scan.angle_increment), time_increment=0.0, scan_time=0.0,
                             range_min=float(scan.range_min), range_max=float(scan.range_max), ranges=r,
                             intensities=np.zeros(0, np.float32))
        self.write(name, SCAN, stamp_ns, msg)

    def odom(self, name: str, stamp_ns: int, x: float, y: float, yaw: float, frame: str = "map") -> None:
        cov = np.zeros(36, np.float64)
        pose = self._t("geometry_msgs/msg/PoseWithCovariance")(pose=self._pose(x, y, yaw), covariance=cov)
        twist = self._t("geometry_msgs/msg/TwistWithCovariance")(
            twist=self._t(TWIST)(linear=self._vec(0, 0, 0), angular=self._vec(0, 0, 0)), covariance=cov)
        self.write(name, ODOM, stamp_ns, self._t(ODOM)(header=self._header(stamp_ns, frame),
                                                       child_frame_id="base_footprint", pose=pose, twist=twist))

    def twist(self, name: str, stamp_ns: int, linear: float, angular: float) -> None:
        self.write(name, TWIST, stamp_ns, self._t(TWIST)(linear=self._vec(linear, 0, 0), angular=self._vec(0, 0, angular)))

    def goals(self, name: str, stamp_ns: int, goals: np.ndarray, frame: str = "map") -> None:
        poses = [self._pose(x, y, 0.0) for x, y in np.asarray(goals, np.float64).reshape(-1, 2)]
        self.write(name, POSES, stamp_ns, self._t(POSES)(header=self._header(stamp_ns, frame), poses=poses))

    def tracks(self, name: str, stamp_ns: int, tracks: np.ndarray, frame: str = "map") -> None:
        """``[n, 5]`` (x, y, vx, vy, radius) as an ``obstacle_detector/Obstacles`` message of circles."""
        Point, Circle = self._t("geometry_msgs/msg/Point"), self._t("obstacle_detector/msg/CircleObstacle")
        circles = [Circle(center=Point(x=float(x), y=float(y), z=0.0), velocity=self._vec(vx, vy, 0.0), radius=float(r),
                          true_radius=float(r)) for x, y, vx, vy, r in np.asarray(tracks, np.float64).reshape(-1, 5)]
        self.write(name, TRACKS, stamp_ns, self._t(TRACKS)(header=self._header(stamp_ns, frame), segments=[],
                                                           circles=circles))


def yaw_of(q) -> float:
    """Heading of a ``geometry_msgs/Quaternion`` (rotation about z)."""
    return math.atan2(2 * (q.w * q.z + q.x * q.y), 1 - 2 * (q.y * q.y + q.z * q.z))


@dataclass
class Replayed:
    """What ``replay`` did: control steps run and commands written per robot namespace."""

    steps: int
    commands: dict[str, int]


def replay(bag: str | Path, policy: str | Path, out: str | Path, *, robots: list[str] | None = None,
           goals: np.ndarray | None = None, tracks: str = "tracked_obstacles", stop_distance: float | None = None,
           mover_shield: float | None = None, stall_recovery: float | None = None,
           held_goal_margin: float | None = None, mover_shield_tracks: str | None = None) -> Replayed:
    """Run the policy over a recorded bag and write its commands to the new bag ``out``.

    ``robots``: the namespaces in slot order (``None``: ``[""]``, the topics ``/scan`` and
    ``/odom`` of one robot). ``tracks``: the topic of each robot's moving-obstacle tracks
    (``obstacle_detector/Obstacles`` in the odometry frame) under its namespace, or one shared
    by the team if absolute (``/...``); read only for a policy trained with ``observation.movers``
    or with the mover shield on. ``stop_distance``, ``mover_shield``, ``stall_recovery``,
    ``held_goal_margin``: the collision monitor's margin, the mover shield's horizon, the stall
    recovery's turn time and the held-goal keep-out's margin, ``mover_shield_tracks``: ``scan``
    for the shield on each robot's own tracks from its scans (no tracks topic read for it)
    (``PolicyRunner``'s; None: the policy's scenario's).
    A control step runs every ``episode.control_period`` from the first scan of the first robot
    once every robot has a scan, a pose (and tracks); each robot uses its latest scan (and
    tracks) and every robot's latest pose at that time.
    """
    from rosbags.highlevel import AnyReader

    robots = [""] if robots is None else list(robots)
    runners = [PolicyRunner(policy, robot=i, stop_distance=stop_distance, mover_shield=mover_shield,
                            stall_recovery=stall_recovery, held_goal_margin=held_goal_margin,
                            mover_shield_tracks=mover_shield_tracks)
               for i in range(len(robots))]
    period_ns = round(runners[0].dt * 1e9)
    scan_topics = {topic(ns, "scan"): i for i, ns in enumerate(robots)}
    odom_topics = {topic(ns, "odom"): i for i, ns in enumerate(robots)}
    track_topics: dict[str, list[int]] = {}
    if runners[0].reads_tracks:
        for i, ns in enumerate(robots):
            track_topics.setdefault(topic(ns, tracks), []).append(i)
    seen_tracks: list[np.ndarray | None] = [None] * len(robots) if track_topics else [np.zeros((0, 5))] * len(robots)
    scans: list[LaserScan | None] = [None] * len(robots)
    poses = np.full((len(robots), 3), np.nan)
    goal_xy = None if goals is None else np.asarray(goals, np.float64).reshape(-1, 2)
    next_tick: int | None = None
    steps, commands = 0, {ns: 0 for ns in robots}
    path = Path(bag)
    if not path.exists():
        raise FileNotFoundError(f"bag {path}: no such file or directory")
    store = typestore(is_ros1(path))
    try:
        with AnyReader([path], default_typestore=store) as reader:
            found = {c.topic for c in reader.connections}
    except Exception as e:  # noqa: BLE001 - rosbags' reader errors share no base class
        raise ValueError(f"bag {path}: not a readable ROS 1 or ROS 2 bag ({str(e).splitlines()[0][:200]})") from None
    missing = sorted((set(scan_topics) | set(odom_topics)) - found)  # checked before ``out`` is created
    if missing:
        raise ValueError(f"bag {path} has no topic {missing[0]} (topics: {sorted(found)})")
    missing = sorted(set(track_topics) - found)
    if missing:
        reader_of = "the policy reads" if runners[0].tracked else "the mover shield reads"
        raise ValueError(f"bag {path} has no topic {missing[0]}: {reader_of} tracked moving obstacles "
                         f"(observation.movers, mover_shield); record a tracker's {TRACKS} there or pass tracks=TOPIC")
    if goal_xy is None and "/goals" not in found:
        raise ValueError(f"bag {path} has no /goals topic: pass goals=[[x, y], ...]")
    with AnyReader([path], default_typestore=store) as reader, BagWriter(out) as writer:
        wanted = set(scan_topics) | set(odom_topics) | set(track_topics) | {"/goals"}
        conns = [c for c in reader.connections if c.topic in wanted]

        def ready() -> bool:
            """Every robot has a scan, a pose and (for a policy that reads them) tracks, and the
            goals are known."""
            return (goal_xy is not None and all(s is not None for s in scans) and not np.isnan(poses).any()
                    and all(t is not None for t in seen_tracks))

        def tick(stamp: int) -> None:
            nonlocal steps
            for i, (ns, runner) in enumerate(zip(robots, runners, strict=True)):
                step = runner.reset if steps == 0 else runner.act
                v, w = step(scans[i], poses, goal_xy, movers=seen_tracks[i])
                writer.twist(topic(ns, "cmd_vel"), stamp, v, w)
                commands[ns] += 1
            steps += 1

        for conn, stamp, raw in reader.messages(connections=conns):
            msg = reader.deserialize(raw, conn.msgtype)
            while next_tick is not None and stamp > next_tick and ready():
                tick(next_tick)
                next_tick += period_ns
            if conn.topic == "/goals":
                if goal_xy is None:
                    goal_xy = goals_of(msg)
            elif conn.topic in track_topics:
                latest = tracks_of(msg)
                for i in track_topics[conn.topic]:
                    seen_tracks[i] = latest
            elif conn.topic in scan_topics:
                scans[scan_topics[conn.topic]] = scan_of(msg)
                if next_tick is None and scan_topics[conn.topic] == 0:
                    next_tick = stamp
            else:
                poses[odom_topics[conn.topic]] = pose_of(msg)
        if next_tick is not None and ready():
            tick(next_tick)
    return Replayed(steps, commands)


@dataclass(frozen=True)
class ReplayConfig:
    bag: str = ""
    """The recorded bag: a ROS 1 ``.bag`` file or a ROS 2 bag directory."""
    policy: str = ""
    """The exported actor (``scripts/export.py format=onnx``)."""
    out: str = ""
    """The new bag with the commands (same kind as ``bag``; never overwritten)."""
    robots: tuple[str, ...] = ("",)
    """Robot namespaces in slot order: ``[tb3_0, tb3_1]`` reads ``/tb3_0/scan``, ``/tb3_0/odom``, ...;
    the default ``[""]`` is one robot on ``/scan`` and ``/odom``."""
    goals: Any = None
    """``[[x, y], ...]`` in the odometry frame; default: the first ``/goals`` PoseArray of the bag."""
    tracks: str = "tracked_obstacles"
    """Each robot's moving-obstacle tracks (``obstacle_detector/Obstacles``, odometry frame) under its
    namespace, or a topic shared by the team if absolute (``/tracks``); read only by a policy
    trained with ``observation.movers`` or with the mover shield on."""
    stop_distance: float | None = None
    """The collision monitor's margin (m): the linear command capped short of the scan's returns;
    default: the policy's scenario's ``robots.stop_distance``."""
    mover_shield: float | None = None
    """The mover shield's horizon (s): commands that would come near a tracked mover replaced;
    default: the policy's scenario's ``robots.mover_shield``."""
    stall_recovery: float | None = None
    """The stall recovery's turn time (s): a robot that stayed within 2 cm for 2 s turns in place
    this long; default: the policy's scenario's ``robots.stall_recovery``."""
    held_goal_margin: float | None = None
    """The held-goal keep-out's margin (m): the linear command capped so the robot stays this far
    outside the tolerance of goals others hold; default: the policy's scenario's
    ``robots.held_goal_margin``."""
    mover_shield_tracks: str | None = None
    """Where the mover shield's tracks come from: ``scan``, each robot's own tracks from its scans
    (``mrta.deploy.tracks``; no tracks topic read for the shield), or ``simulator``, the ``tracks``
    topic; default: the policy's scenario's ``robots.mover_shield_tracks``."""


def main(argv: list[str] | None = None) -> int:
    """``python scripts/replay_bag.py bag=IN policy=ACTOR.onnx out=OUT [robots=[ns, ...]] [goals=[[x, y], ...]] [tracks=TOPIC]
    [stop_distance=M] [mover_shield=S] [stall_recovery=S] [held_goal_margin=M] [mover_shield_tracks=scan]``"""
    import sys

    from mrta.config import (
        ConfigError,
        build,
        cli_args,
        new_output,
        parse_overrides,
        require_extra,
        undone_on_failure,
    )

    args = cli_args(argv, main.__doc__)
    if args is None:
        return 0
    try:
        cfg = build(ReplayConfig, parse_overrides(args))
        for module in ("onnxruntime", "rosbags"):
            require_extra(module, "scripts/replay_bag.py", "deploy")
        for key in ("bag", "policy", "out"):
            if not getattr(cfg, key):
                raise ConfigError(f"{key}= is required")
        open_actor(cfg.policy)  # a missing, foreign or unreadable actor is named before anything is read
        new_output("out", cfg.out)
        if is_ros1(cfg.bag) != is_ros1(cfg.out):
            raise ConfigError(f"out={cfg.out} must be the same kind of bag as bag={cfg.bag} (ROS 1: a .bag file)")
        goals = None
        if cfg.goals is not None:
            try:
                goals = np.asarray(cfg.goals, dtype=np.float64) if isinstance(cfg.goals, list) else None
            except (TypeError, ValueError):  # ragged pairs, words
                goals = None
            if goals is None or goals.ndim != 2 or goals.shape[1] != 2 or len(goals) == 0 or not np.isfinite(goals).all():
                raise ConfigError(f"goals must be a list of [x, y] pairs of finite numbers, got {cfg.goals!r}")
        if len(set(cfg.robots)) != len(cfg.robots):
            raise ConfigError(f"robots must name each namespace once, got {list(cfg.robots)!r}")
        if not cfg.tracks.strip("/"):
            raise ConfigError(f"tracks must name a topic, got {cfg.tracks!r}")
        for key in ("stop_distance", "mover_shield", "stall_recovery", "held_goal_margin"):
            value = getattr(cfg, key)
            if value is not None and not (math.isfinite(value) and value > 0):  # the builder has checked it is a number
                raise ConfigError(f"{key} must be > 0 and finite, got {value!r}")
        with undone_on_failure(cfg.out, existed=False):  # no half-written bag
            done = replay(cfg.bag, cfg.policy, cfg.out, robots=list(cfg.robots), goals=goals, tracks=cfg.tracks,
                          stop_distance=cfg.stop_distance, mover_shield=cfg.mover_shield,
                          stall_recovery=cfg.stall_recovery, held_goal_margin=cfg.held_goal_margin,
                          mover_shield_tracks=cfg.mover_shield_tracks)
    except (ConfigError, FileNotFoundError, FileExistsError, ValueError) as e:
        print(f"replay_bag: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("replay_bag: interrupted: no bag written", file=sys.stderr)
        return 130
    print(f"wrote {cfg.out}: {done.steps} control steps, cmd_vel for {', '.join(topic(ns, 'cmd_vel') for ns in cfg.robots)}")
    return 0
