"""The sections of a scenario (``arena``, ``robots``, ``goals``, ...): one frozen dataclass each,
every field with its unit, default and meaning. ``mrta.envs.scenario.ScenarioSpec`` puts them
together, checks their ranges and loads them from YAML."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Literal


@dataclass(frozen=True)
class Arena:
    size: float = 5.0
    """Side of the square arena in metres; walls bound ``[0, size]^2``."""


@dataclass(frozen=True)
class Robots:
    slots: int = 4
    """Agent slots of the environment (fixed for a run; a stage may activate fewer)."""
    count: int = 4
    """Active robots in this scenario."""
    radius: float = 0.2
    """Collision radius in metres (TurtleBot3 Waffle Pi footprint is about 0.2 m)."""
    max_linear_speed: float = 0.26
    """m/s; the last linear bin (action +1) drives forward at this speed."""
    max_reverse_speed: float | None = None
    """m/s; the first linear bin (action -1) drives backwards at this speed, and the bins in
    between are evenly spaced. ``null``: ``max_linear_speed`` (the paper's symmetric mapping,
    middle bin 0); ``0``: forward only, the 17 bins from 0 to ``max_linear_speed``."""
    max_angular_speed: float = 1.82
    """rad/s; action +1 maps to this counter-clockwise turn rate."""
    stop_distance: float | None = None
    """Collision monitor (m): each step's linear command is capped so that the robot's disc,
    grown by this margin, reaches no return of its last lidar scan within the control period
    (``mrta.envs.actions.monitor_speed``; turning is never limited). ``null``: off; a margin
    must be > 0, since a disc stopped exactly touching counts as a contact."""
    mover_shield: float | None = None
    """Mover shield horizon (s): each step, a command that would bring the robot within
    ``mover_shield_margin`` of a moving obstacle extrapolated over this horizon is replaced by
    the clearest of a fixed grid of commands against the movers and the robot's last scan
    (``mrta.envs.shield``). It reads the movers' true positions and velocities, which a robot
    gets from a tracker. ``null``: off."""
    mover_shield_tracks: Literal["simulator", "scan"] = "simulator"
    """Mover shield: where the moving obstacles it reads come from. ``simulator``: their true
    positions and velocities (with the ``mover_shield_delay``, ``_seen_only`` and ``_noise``
    keys below to play a tracker); ``scan``: each robot's own tracks from its scans, its pose and
    its teammates' positions (``mrta.envs.tracker.ScanTracker``), what a robot without an
    external tracker has."""
    mover_shield_margin: float = 0.05
    """Mover shield: the free distance (m) a command must keep from every mover to pass unchanged."""
    mover_shield_delay: float = 0.0
    """Mover shield: how old (s) the moving obstacles' positions and velocities it reads are, as
    from a tracker with this latency: those of ``round(delay / control_period)`` control periods
    earlier (since the episode began at most), which the shield brings forward to now at their
    velocities then, as with stamped tracks; a turn or bounce within the delay is missed. ``0``:
    the current ones. Simulation only: on a robot the tracker's own latency applies."""
    mover_shield_seen_only: bool = False
    """Mover shield: read only the movers the robot's own last scan returns from (a return
    within ``mrta.envs.shield.SEEN_TOLERANCE`` of the disc), as a tracker on the robot that keeps
    no track out of sight; the others, behind obstacles, teammates or out of range, count as
    absent. ``false``: every mover in the arena. Simulation only: on a robot the tracker decides."""
    mover_shield_position_noise: float = 0.0
    """Mover shield: standard deviation (m) of a zero-mean Gaussian error added to each coordinate
    of every mover position the shield reads, drawn anew each step (from the world's generator),
    as a tracker's error. ``0``: exact. Simulation only."""
    mover_shield_velocity_noise: float = 0.0
    """Mover shield: the same for each velocity component (m/s). ``0``: exact. Simulation only."""
    held_goal_margin: float | None = None
    """Held-goal keep-out (m): each step a driving robot's linear command is capped so that its
    centre stays this margin outside ``goals.tolerance`` of every goal another robot holds, the
    collision monitor's rule with those goal centres as its returns
    (``mrta.envs.actions.held_goal_speed``; turning is never limited). It reads the goals and the
    team's claims, which a robot has (the observation's claimed flags). A robot already inside
    such a goal's tolerance drives out unhindered. ``null``: off."""
    stall_recovery: float | None = None
    """Stall recovery (s): a driving robot that stayed within 2 cm of one point for 2 s turns in
    place this long at half ``max_angular_speed``, towards the more open half of its scan, before
    the policy drives again (``mrta.envs.recovery``; the monitor and the shield still judge the
    turn). ``null``: off."""


@dataclass(frozen=True)
class Goals:
    slots: int = 4
    """Goal slots of the environment (fixed for a run)."""
    count: int = 4
    """Active goals (the paper: as many as robots)."""
    tolerance: float = 0.25
    """A robot whose centre comes within this distance of a goal reaches it (m)."""
    resample: Literal["on_success", "every_n_episodes", "every_episode"] = "on_success"
    """When goals move: after an all-goals episode (paper training), every n (paper test), always."""
    resample_every: int = 5
    """n for ``every_n_episodes`` (the paper's test protocol uses 5)."""


@dataclass(frozen=True)
class StaticObstacles:
    circles: int = 6
    """Number of cylinders."""
    boxes: int = 6
    """Number of rectangles."""
    circle_radius: tuple[float, float] = (0.1, 0.25)
    """Uniform range of cylinder radii (m)."""
    box_half_size: tuple[float, float] = (0.1, 0.25)
    """Uniform range of each rectangle half side (m), drawn per side."""
    rotate_boxes: bool = True
    """Rectangles get a uniform random yaw; False keeps them axis-aligned."""
    circle_slots: int | None = None
    """Cylinder slots (a later stage may use up to this many); default: ``circles``."""
    box_slots: int | None = None
    """Rectangle slots; default: ``boxes``."""


@dataclass(frozen=True)
class MovingObstacles:
    count: int = 2
    """Number of moving cylinders."""
    radius: float = 0.2
    """Their radius (m)."""
    speed: float | tuple[float, float] = 0.2
    """Their speed (m/s), or a ``[low, high]`` range each obstacle's speed is drawn from
    (uniformly, at every layout of the movers: every episode)."""
    motion: Literal["bounce", "waypoints"] = "bounce"
    """``bounce``: straight lines reflected by walls and obstacles; ``waypoints``: random targets."""
    slots: int | None = None
    """Moving-obstacle slots; default: ``count``."""

    @property
    def speed_range(self) -> tuple[float, float]:
        """``(low, high)`` of the speeds drawn; ``(speed, speed)`` for one speed."""
        return self.speed if isinstance(self.speed, tuple) else (self.speed, self.speed)


@dataclass(frozen=True)
class Spawn:
    obstacle_gap: float = 0.45
    """Minimum free gap between obstacles and from obstacles to walls (m), so robots can pass."""
    robot_clearance: float = 0.15
    """Minimum free gap around a spawned robot to any obstacle, wall or robot (m)."""
    goal_clearance: float = 0.1
    """Minimum free gap between a parked robot on a goal and any obstacle or wall (m)."""
    min_robot_goal_distance: float = 1.0
    """No goal closer than this to any robot at spawn (m)."""
    max_robot_goal_distance: float | None = None
    """Optional upper bound on each robot's distance to its nearest goal at spawn (m)."""
    moving_clearance: float = 0.6
    """Minimum distance from a moving obstacle to a robot or goal at spawn (m)."""
    attempts: int = 64
    """Candidate positions drawn per entity per round (vectorized rejection sampling)."""
    rounds: int = 32
    """Rounds of candidates before the arena is declared too crowded."""


@dataclass(frozen=True)
class Episode:
    t_max: float = 120.0
    """Episode time limit in seconds (paper: 120 s); reaching it truncates."""
    control_period: float = 0.1
    """Seconds between two actions."""
    substeps: int | None = None
    """Integration sub-steps per action; default: the fewest that keep every relative motion
    under a quarter of the thinnest collision margin (no tunnelling)."""
    collision_rule: Literal["end_episode", "end_agent"] = "end_episode"
    """``end_episode``: any collision ends the episode for all (paper); ``end_agent``: only
    the robot that collided stops, parked as an obstacle."""


@dataclass(frozen=True)
class Lidar:
    beams: int = 360
    """Beams over 360 degrees (LDS-01: 360)."""
    range_min: float = 0.12
    """Readings below this are reported as this (m)."""
    range_max: float = 3.5
    """Readings beyond this are reported as this (m)."""
    noise_std: float = 0.0
    """Std of additive Gaussian noise on each reading (m)."""


@dataclass(frozen=True)
class Observation:
    history: int = 1
    """Frames of goal and lidar features stacked, newest first (paper: 75)."""
    lidar_bins: int | None = None
    """Lidar readings in the observation after min-pooling adjacent beams; default: ``beams``."""
    claimed_flags: bool = True
    """Add a per-goal 'claimed' flag (not in the paper; see docs/paper-deviations.md)."""
    hide_claimed: bool = False
    """Mask a claimed goal out of every other robot's observation (goal_mask), as if the claim were broadcast
    and the goal removed from the task list; the robot parked on it stays visible to the lidar."""
    movers: int = 0
    """Tracked moving obstacles per robot (not in the paper; docs/paper-deviations.md): the
    nearest ``movers`` active moving obstacles whose surface is within ``lidar.range_max``,
    each as its centre and velocity in the robot's frame (what a lidar obstacle tracker on the
    robot reports), nearest first, with a mask; 0: none (the paper's observation)."""
    assignment: bool = False
    """Add ``goal_assigned``, a one-hot of the goal that a minimum-total-distance matching of the
    team's driving robots to the unclaimed goals gives this robot (all zero for a robot left
    without one; not in the paper, docs/paper-deviations.md): the matching the ``assigned_progress``
    reward pays progress towards, which every robot can solve from what it already shares with
    its team (poses, goals, claims)."""


@dataclass(frozen=True)
class Reward:
    goal: float = 100.0
    """Reward for reaching an unclaimed goal (eq. 3)."""
    goal_unmatched: float | None = None
    """Reward instead of ``goal`` for claiming a goal that the team's minimum-total-distance
    matching (``observation.assignment``'s) gave another robot at the start of the step; null:
    ``goal`` for every claim (the paper). Not in the paper: docs/paper-deviations.md."""
    occupied_goal: float = 0.0
    """Reward, instead of the motion terms, while at a goal another robot holds (eq. 3)."""
    collision: float = -100.0
    """Reward for colliding (eq. 3)."""
    terms: dict[str, dict[str, Any]] = field(
        default_factory=lambda: {
            "distance": {"weight": 1.0},
            "heading": {"weight": 1.0},
            "obstacle": {"weight": 1.0},
            "others": {"weight": 1.0},
            "time": {"weight": 1.0},
        }
    )
    """Motion terms ``name: {weight: w, param: value}``, summed while moving (eq. 3-8);
    names from ``mrta.envs.rewards.REWARD_TERMS`` or ``package.module:function``."""


@dataclass(frozen=True)
class Sim:
    backend: Literal["torch", "pymunk"] = "torch"
    """``torch``: the batched kinematic world (fast, for training). ``pymunk``: the same world with
    contact physics, one ``pymunk.Space`` per arena (CPU only; for checking a trained policy)."""
    compile: Literal["auto", True, False] = "auto"
    """torch.compile the simulator kernels (lidar, physics sub-step, spawn distances): ``true``,
    ``false``, or ``auto``: compiled from ``AUTO_COMPILE_MIN_ENVS`` arenas on (below that the
    seconds of compiling outweigh the gain), eager with one warning where compiling fails (no
    C++ compiler), and eager when the environment variable ``MRTA_SIM_COMPILE=0`` is set (the
    test suite sets it)."""
    pymunk_steps: int = 5
    """pymunk backend: physics steps per world sub-step (0.1 s control period / 5 = 20 ms each)."""
