"""The on-robot runner: from raw scans (ROS conventions) and poses only, the same observation
and the same actions as the policy inside the simulator, on recorded episodes."""

import math
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
import torch

ort = pytest.importorskip("onnxruntime")
pytest.importorskip("onnx")  # policy_alone() writes the shipped actor's copy without layers

from conftest import policy_alone  # noqa: E402

from mrta.deploy import LaserScan, PolicyRunner, ScanResampler  # noqa: E402
from mrta.envs import make_env  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
ACTOR = policy_alone()  # the shipped actor with its default safety layers off: each test names the layers it runs


def lds01(ranges: np.ndarray, range_max: float) -> LaserScan:
    """A simulator scan as the LDS-01 driver publishes it: 360 readings from 0 rad
    counter-clockwise, 0 where nothing was hit."""
    raw = np.where(ranges >= range_max - 1e-6, 0.0, ranges)
    return LaserScan(raw, angle_min=0.0, angle_increment=2 * math.pi / 360, range_min=0.12, range_max=3.5)


def half_degree_clockwise(ranges: np.ndarray) -> LaserScan:
    """The same readings as a 720-beam clockwise scan starting behind the robot (angle_min = pi,
    increment -0.5 deg), no returns as inf and junk at the half-degree beams in between."""
    raw = np.full(720, np.nan)
    k = np.arange(360)
    raw[(2 * (180 - k)) % 720] = np.where(ranges >= 3.5 - 1e-6, np.inf, ranges)  # reading j at pi - j * 0.5 deg
    return LaserScan(raw, angle_min=math.pi, angle_increment=-math.pi / 360, range_min=0.12, range_max=3.5)


def raw_inputs(w) -> tuple[np.ndarray, ...]:
    """What a robot's sensors and the team's localisation give: every robot's 360 noise-free
    ranges, the poses ``[R, 3]`` and the goals ``[G, 2]`` of arena 0."""
    poses = torch.cat((w.robot_pos[0], w.robot_yaw[0, :, None]), -1).numpy()
    return w.lidar()[0].numpy(), poses, w.goal_pos[0].numpy()


@dataclass
class Step:
    """One recorded control step of arena 0: the raw inputs and what the policy commanded."""

    ranges: np.ndarray  # [R, 360]
    poses: np.ndarray  # [R, 3]
    goals: np.ndarray  # [G, 2]
    commands: list  # per robot (m/s, rad/s); (0, 0) for a robot that does not act
    observation: dict  # the env's per-robot observation entries [R, ...]
    movers: np.ndarray  # [n, 5] the active moving obstacles (x, y, vx, vy, radius)


def movers_of(w) -> np.ndarray:
    """What a moving-obstacle tracker gives: ``[n, 5]`` (x, y, vx, vy, radius) of the active
    movers of arena 0."""
    tracks = torch.cat((w.mov_pos[0], w.mov_vel[0], w.mov_r[0, :, None]), -1)
    return tracks[w.mov_active[0]].numpy()


def record(seed: int, episodes: int, actor: Path = ACTOR) -> list[list[Step]]:
    """Episodes of an ONNX actor inside the env of the scenario it carries, on the env's own
    observation."""
    from mrta.deploy.runner import read_scenario

    session = ort.InferenceSession(str(actor), providers=["CPUExecutionProvider"])
    env = make_env(read_scenario(session), num_envs=1)
    env.set_seed(seed)
    names = [i.name for i in session.get_inputs()]
    runner = PolicyRunner(actor)  # only for its bin-to-twist mapping
    out = []
    for _ in range(episodes):
        td, steps = env.reset(), []
        for _ in range(1200):
            obs = {k: td["agents", "observation", k][0].numpy() for k in names}
            acting = td["agents", "active"][0, :, 0]
            lin, ang = torch.zeros(1, env.R, dtype=torch.long), torch.zeros(1, env.R, dtype=torch.long)
            for i in range(env.R):
                a, b = session.run(None, {k: v[i][None] for k, v in obs.items()})
                lin[0, i], ang[0, i] = int(a[0]), int(b[0])
            commands = [runner.twist(int(lin[0, i]), int(ang[0, i])) if acting[i] else (0.0, 0.0) for i in range(env.R)]
            steps.append(Step(*raw_inputs(env.world), commands, obs, movers_of(env.world)))
            td["agents", "action", "linear"], td["agents", "action", "angular"] = lin, ang
            td = env.step(td)["next"]
            if td["done"].item():
                break
        out.append(steps)
    return out


def check_runners(episodes: list[list[Step]], scan_fn, actor: Path = ACTOR) -> int:
    """Every robot's runner, from the raw scan, the poses, the goals and the movers' tracks
    only, builds the env's observation and commands what the policy commanded, on every step;
    returns steps checked."""
    runners = [PolicyRunner(actor, robot=i) for i in range(4)]
    checked = 0
    for steps in episodes:
        for k, st in enumerate(steps):
            for i, r in enumerate(runners):
                got = (r.reset if k == 0 else r.act)(scan_fn(st.ranges[i]), st.poses, st.goals, movers=st.movers)
                for name, value in st.observation.items():
                    np.testing.assert_allclose(r.last_observation[name].astype(np.float32), value[i].astype(np.float32),
                                               rtol=1e-4, atol=2e-3, err_msg=f"robot {i} step {k} {name}")
                assert got == st.commands[i], f"robot {i} step {k}"
            checked += 1
    return checked


@pytest.fixture(scope="module")
def episodes():
    return record(seed=5, episodes=2)


def test_runner_chooses_the_policys_actions_from_raw_lds01_scans_and_poses(episodes):
    parked = sum(c == (0.0, 0.0) for st in episodes[0] for c in st.commands)
    assert check_runners(episodes, lambda r: lds01(r, 3.5)) > 100 and parked > 0  # robots park on goals


def test_runner_reads_any_beam_count_and_angle_convention(episodes):
    assert check_runners(episodes[:1], half_degree_clockwise) > 20


def smoke_actor(tmp_path_factory, override: str) -> Path:
    """A policy of two smoke iterations on the full scene with one observation ``override``
    (``env.overrides.observation.KEY=VALUE``), exported as ONNX without safety layers."""
    from mrta.eval.export import export
    from mrta.train.cli import main as train_main

    root = tmp_path_factory.mktemp("actor")
    assert train_main(["preset=smoke", f"runs_dir={root}", "exp_name=a", "env.scenario=full",
                       f"env.overrides.observation.{override}", "collector.total_frames=256", "env.deploy={}"]) == 0
    return export(root / "a" / "checkpoints" / "last.pt", "onnx", root / "actor.onnx")


@pytest.fixture(scope="module")
def mover_actor(tmp_path_factory) -> Path:
    """A policy that reads two tracked movers."""
    return smoke_actor(tmp_path_factory, "movers=2")


@pytest.fixture(scope="module")
def mover_episodes(mover_actor):
    return record(seed=3, episodes=3, actor=mover_actor)


def test_runner_builds_the_tracked_movers_the_env_observes(mover_actor, mover_episodes):
    seen = sum(int(st.observation["mover_mask"].sum()) for steps in mover_episodes for st in steps)
    assert check_runners(mover_episodes, lambda r: lds01(r, 3.5), actor=mover_actor) > 20 and seen > 20
    r = PolicyRunner(mover_actor, robot=0)
    st = mover_episodes[0][0]
    with pytest.raises(ValueError, match="pass movers"):
        r.reset(lds01(st.ranges[0], 3.5), st.poses, st.goals)
    with pytest.raises(ValueError, match=r"movers must be \[n, 5\]"):
        r.reset(lds01(st.ranges[0], 3.5), st.poses, st.goals, movers=np.zeros((2, 4)))


@pytest.fixture(scope="module")
def assignment_actor(tmp_path_factory) -> Path:
    """A policy that reads the team matching's goal."""
    return smoke_actor(tmp_path_factory, "assignment=true")


def test_runner_solves_the_team_matching_the_env_observes(assignment_actor):
    episodes = record(seed=4, episodes=2, actor=assignment_actor)
    assigned = [st.observation["goal_assigned"] for steps in episodes for st in steps]
    assert all(((a.sum(-1) == 1) | (a.sum(-1) == 0)).all() for a in assigned)  # one goal or none per robot
    assert len({a.argmax(-1).tobytes() for a in assigned}) > 1  # the matching changes as the robots move
    assert check_runners(episodes, lambda r: lds01(r, 3.5), actor=assignment_actor) > 20


def test_scan_conventions_map_to_the_simulators_readings():
    res = ScanResampler(beams=8, bins=4, range_min=0.12, range_max=3.5)
    scan = LaserScan(np.array([1.0, np.inf, 0.0, np.nan, -np.inf, 0.05, 9.0, 2.0]), 0.0, 2 * math.pi / 8, 0.12, 3.5)
    # beams: 1.0 | 3.5 (inf: no return) | 3.5 (0: LDS-01 no return) | 3.5 (nan) | 0.12 (-inf: too close)
    # | 0.12 (below range_min) | 3.5 (above range_max) | 2.0; then min-pooled in pairs
    np.testing.assert_allclose(res(scan), [1.0, 3.5, 0.12, 2.0], rtol=1e-6)
    narrow = LaserScan(np.ones(3), -2 * math.pi / 8, 2 * math.pi / 8, 0.12, 3.5)  # covers -45..45 deg only
    np.testing.assert_allclose(ScanResampler(8, 8, 0.12, 3.5)(narrow), [1, 1, 3.5, 3.5, 3.5, 3.5, 3.5, 1])


def test_runner_needs_no_torch():
    code = ("import sys, numpy as np; sys.modules['torch'] = None\n"
            "from mrta.deploy import LaserScan, PolicyRunner\n"
            f"r = PolicyRunner({str(ACTOR)!r}, robot=1)\n"
            "scan = LaserScan(np.zeros(360), 0.0, np.pi / 180, 0.12, 3.5)\n"
            "poses = np.array([[1.0, 1.0, 0.0], [2.0, 2.0, 1.0], [3.0, 1.0, 0.0], [4.0, 4.0, 3.0]])\n"
            "goals = np.array([[4.0, 1.0], [1.0, 4.0], [2.5, 2.5], [0.5, 0.5]])\n"
            "tracks = np.array([[2.0, 3.0, 0.1, 0.0, 0.2]])  # x, y, vx, vy, radius (ignored without movers)\n"
            "r.reset(scan, poses, goals, movers=tracks); v, w = r.act(scan, poses, goals, movers=tracks)\n"
            "assert 0.0 <= v <= 0.26 and abs(w) <= 1.82, (v, w)\nprint('ok')")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0 and out.stdout.strip() == "ok", out.stderr


def test_tracks_are_brought_forward_by_their_age():
    scan = LaserScan(np.full(360, 3.5), 0.0, math.pi / 180, 0.12, 3.5)
    poses = np.array([[1.0, 1.0, 0.0], [2.0, 2.0, 1.0], [3.0, 1.0, 0.0], [4.0, 4.0, 3.0]])
    goals = np.array([[4.0, 1.0], [1.0, 4.0], [2.5, 2.5], [0.5, 0.5]])
    old = np.array([[1.5, 1.2, -0.2, 0.0, 0.2]])  # 0.5 s before the scan, heading for robot 0
    now = np.array([[1.4, 1.2, -0.2, 0.0, 0.2]])
    commands, tracks = [], []
    for movers, age in ((old, 0.5), (now, 0.0)):
        r = PolicyRunner(ACTOR, robot=0, mover_shield=1.0)
        r.reset(scan, poses, goals, movers=movers, movers_age=age)
        commands.append(r.act(scan, poses, goals, movers=movers, movers_age=age))
        tracks.append(r.tracks)
    assert commands[0] == commands[1]
    np.testing.assert_allclose(tracks[0], now)
    with pytest.raises(ValueError, match="movers_age"):
        PolicyRunner(ACTOR, robot=0, mover_shield=1.0).reset(scan, poses, goals, movers=old, movers_age=-0.1)


def test_bad_inputs_are_named():
    r = PolicyRunner(ACTOR, robot=0)
    scan, none = LaserScan(np.zeros(360), 0.0, math.pi / 180, 0.12, 3.5), np.zeros((0, 5))
    with pytest.raises(RuntimeError, match="reset"):
        r.act(scan, np.zeros((4, 3)), np.ones((4, 2)), movers=none)
    with pytest.raises(ValueError, match="poses must hold 1 to 4"):
        r.reset(scan, np.zeros((5, 3)), np.ones((4, 2)), movers=none)
    with pytest.raises(ValueError, match="goals must hold 1 to 4"):
        r.reset(scan, np.zeros((4, 3)), np.ones((0, 2)), movers=none)
    with pytest.raises(ValueError, match="angle_increment"):
        r.reset(LaserScan(np.zeros(360), 0.0, 0.0, 0.12, 3.5), np.zeros((4, 3)), np.ones((4, 2)), movers=none)
    # a transposed or flattened array is refused, never read row by row as something else
    with pytest.raises(ValueError, match=r"poses must be \[n, 3\] \(x, y, yaw\), got shape \[3, 2\]"):
        r.reset(scan, np.zeros((2, 3)).T, np.ones((4, 2)), movers=none)
    with pytest.raises(ValueError, match=r"goals must be \[n, 2\] \(x, y\), got shape \[8\]"):
        r.reset(scan, np.zeros((4, 3)), np.ones(8), movers=none)
    with pytest.raises(ValueError, match="poses must be finite"):
        r.reset(scan, np.full((4, 3), np.nan), np.ones((4, 2)), movers=none)
    with pytest.raises(ValueError, match=r"scan.ranges must be one reading per beam"):
        r.reset(LaserScan(np.zeros((2, 180)), 0.0, math.pi / 180, 0.12, 3.5), np.zeros((4, 3)), np.ones((4, 2)), movers=none)
    with pytest.raises(ValueError, match="scan must be a LaserScan"):
        r.reset(None, np.zeros((4, 3)), np.ones((4, 2)), movers=none)
    r.reset(scan, np.zeros((4, 3)), np.ones((4, 2)), movers=none)
    with pytest.raises(ValueError, match="t must be the seconds since the episode started"):
        r.act(scan, np.zeros((4, 3)), np.ones((4, 2)), t=float("nan"), movers=none)
    for robot in (1.5, "0", True):
        with pytest.raises(ValueError, match="robot must be a slot"):
            PolicyRunner(ACTOR, robot=robot)
    with pytest.raises(ValueError, match="scenario has no 'lidar' section"):
        PolicyRunner(ACTOR, scenario={})
    assert PolicyRunner(ACTOR, robot=np.int64(2)).robot == 2


def write_bag(path: Path, steps: list[Step], robots: list[str], t0_ns: int = 1_700_000_000 * 10**9,
              tracks: bool = True) -> None:
    """Each step as the robots would record it: scans, odometry and (``tracks``) every robot's
    tracker output ``/<ns>/tracked_obstacles`` (the active movers)."""
    from mrta.deploy.bags import BagWriter

    with BagWriter(path) as bag:
        bag.goals("/goals", t0_ns, steps[0].goals)
        for k, st in enumerate(steps):
            stamp = t0_ns + k * 100_000_000
            for i, ns in enumerate(robots):
                bag.scan(f"/{ns}/scan", stamp, lds01(st.ranges[i], 3.5))
                bag.odom(f"/{ns}/odom", stamp, *st.poses[i])
                if tracks:
                    bag.tracks(f"/{ns}/tracked_obstacles", stamp, st.movers)


@pytest.mark.parametrize(("policy", "kind"), [("shipped", "ros2"), ("shipped", "ros1"), ("movers", "ros2"),
                                              ("movers", "ros1")])
def test_replay_bag_writes_the_policys_cmd_vel(request, tmp_path, policy, kind):
    """A bag recorded from a simulator episode: the replayed /tb3_i/cmd_vel are the commands the
    policy gave in the simulator, step by step (a policy with tracked movers reads them from the
    bag's obstacle_detector/Obstacles)."""
    pytest.importorskip("rosbags")
    from rosbags.highlevel import AnyReader

    actor, steps = ((ACTOR, request.getfixturevalue("episodes")[0]) if policy == "shipped" else
                    (request.getfixturevalue("mover_actor"), request.getfixturevalue("mover_episodes")[0][:200]))
    robots = [f"tb3_{i}" for i in range(4)]
    suffix = ".bag" if kind == "ros1" else ""
    bag, out = tmp_path / f"episode{suffix}", tmp_path / f"commands{suffix}"
    write_bag(bag, steps, robots)
    res = subprocess.run([sys.executable, str(ROOT / "scripts" / "replay_bag.py"), f"bag={bag}", f"policy={actor}",
                          f"out={out}", f"robots=[{','.join(robots)}]"], capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    sent: dict[str, list] = {f"/{ns}/cmd_vel": [] for ns in robots}
    with AnyReader([out]) as reader:
        for conn, _, raw in reader.messages():
            msg = reader.deserialize(raw, conn.msgtype)
            sent[conn.topic].append((msg.linear.x, msg.angular.z))
    for i, ns in enumerate(robots):
        expected = [st.commands[i] for st in steps]
        assert len(sent[f"/{ns}/cmd_vel"]) == len(expected)
        np.testing.assert_allclose(sent[f"/{ns}/cmd_vel"], expected, atol=1e-6, err_msg=ns)


def test_replay_bag_bad_input_is_one_line(tmp_path, episodes, mover_actor):
    write_bag(tmp_path / "b", episodes[0][:3], ["tb3_0"])
    write_bag(tmp_path / "untracked", episodes[0][:3], ["tb3_0"], tracks=False)
    script = str(ROOT / "scripts" / "replay_bag.py")
    cases = [
        ([f"bag={tmp_path / 'b'}", f"policy={ACTOR}", f"out={tmp_path / 'b'}"], "exists"),
        ([f"bag={tmp_path / 'none'}", f"policy={ACTOR}", f"out={tmp_path / 'o1'}"], "no such file"),
        ([f"bag={tmp_path / 'b'}", f"policy={ACTOR}", f"out={tmp_path / 'o2'}", "robots=[tb3_5]"], "no topic /tb3_5/"),
        ([f"bag={tmp_path / 'b'}", f"policy={ACTOR}", f"out={tmp_path / 'o3'}", "goals=[1, 2]"], "goals must be a list"),
        ([f"bag={tmp_path / 'b'}", f"policy={ACTOR}", f"out={tmp_path / 'o4.bag'}"], "same kind of bag"),
        ([f"bag={tmp_path / 'untracked'}", f"policy={mover_actor}", f"out={tmp_path / 'o5'}", "robots=[tb3_0]"],
         "no topic /tb3_0/tracked_obstacles: the policy reads tracked moving obstacles"),
        ([f"bag={tmp_path / 'untracked'}", f"policy={ACTOR}", f"out={tmp_path / 'o7'}", "robots=[tb3_0]", "mover_shield=1"],
         "no topic /tb3_0/tracked_obstacles: the mover shield reads tracked moving obstacles"),
        ([f"bag={tmp_path / 'b'}", f"policy={mover_actor}", f"out={tmp_path / 'o6'}", "robots=[tb3_0]", "tracks=/"],
         "tracks must name a topic"),
        ([f"bag={tmp_path / 'b'}", f"policy={ACTOR}", f"out={tmp_path / 'o8'}", "goals=[[1, 2], [3]]"], "goals must be a list"),
        ([f"bag={tmp_path / 'b'}", f"policy={ACTOR}", f"out={tmp_path / 'o9'}", "goals=[[.nan, 2]]"], "finite numbers"),
        ([f"bag={tmp_path / 'b'}", f"policy={ACTOR}", f"out={tmp_path / 'o10'}", "robots=[tb3_0, tb3_0]"],
         "each namespace once"),
        ([f"bag={tmp_path / 'b'}", f"policy={ACTOR}", f"out={tmp_path / 'b' / 'metadata.yaml' / 'o'}"], "is a file"),
        ([f"bag={tmp_path / 'b'}", f"policy={ACTOR}", f"out={tmp_path / 'o11'}", "goals=[[1, 2], [2, 3], [3, 4], [4, 5], [5, 6]]",
          "robots=[tb3_0]"], "goals must hold"),
    ]
    for args, match in cases:
        res = subprocess.run([sys.executable, script, *args], capture_output=True, text=True, timeout=120)
        assert res.returncode == 2 and match in res.stderr and "Traceback" not in res.stderr, (args, res.stderr)
        assert len(res.stderr.strip().splitlines()) == 1
    assert not [p for p in tmp_path.iterdir() if p.name.startswith("o")]  # no half-written bag left behind


def test_replay_reads_one_tracks_topic_shared_by_the_team(tmp_path, mover_actor, mover_episodes):
    """``tracks=/TOPIC``: every robot's runner reads the same absolute topic."""
    from mrta.deploy.bags import BagWriter, replay

    steps, robots = mover_episodes[0][:40], [f"tb3_{i}" for i in range(4)]
    with BagWriter(tmp_path / "shared") as bag:
        bag.goals("/goals", 0, steps[0].goals)
        for k, st in enumerate(steps):
            for i, ns in enumerate(robots):
                bag.scan(f"/{ns}/scan", k * 100_000_000, lds01(st.ranges[i], 3.5))
                bag.odom(f"/{ns}/odom", k * 100_000_000, *st.poses[i])
            bag.tracks("/tracks", k * 100_000_000, st.movers)
    done = replay(tmp_path / "shared", mover_actor, tmp_path / "out", robots=robots, tracks="/tracks")
    assert done.steps == len(steps)
    with pytest.raises(ValueError, match="no topic /tb3_0/tracked_obstacles"):
        replay(tmp_path / "shared", mover_actor, tmp_path / "out2", robots=robots)
    assert not (tmp_path / "out2").exists()  # refused before any output is written


def test_runner_applies_the_scenarios_collision_monitor():
    from mrta.deploy.runner import monitor_speed, open_actor, read_scenario

    spec = read_scenario(open_actor(ACTOR))
    plain = PolicyRunner(ACTOR, scenario=spec)
    monitored = PolicyRunner(ACTOR, scenario={**spec, "robots": {**spec["robots"], "stop_distance": 0.005}})
    ranges = np.zeros(360)
    ranges[:3] = ranges[-3:] = 0.21  # a thin pole 1 cm ahead of the disc (5 mm margin), nothing else
    pole = LaserScan(ranges, angle_min=0.0, angle_increment=2 * math.pi / 360, range_min=0.12, range_max=3.5)
    poses, goals = np.array([[1.0, 1.0, 0.0]]), np.array([[3.0, 1.0]])
    v, w = plain.reset(pole, poses, goals)
    capped = monitor_speed(v, w, plain.lidar, plain.scan_angles, 0.2, 0.005, 0.1)
    assert 0 < capped < v  # the policy drives on, the monitor slows it
    assert monitored.reset(pole, poses, goals) == (capped, w)
    assert PolicyRunner(ACTOR, stop_distance=0.005).reset(pole, poses, goals) == (capped, w)
    with pytest.raises(ValueError, match="stop_distance must be > 0"):
        PolicyRunner(ACTOR, stop_distance=0.0)


def test_runner_applies_the_mover_shield_to_tracked_movers():
    from mrta.deploy.runner import ShieldSettings, open_actor, read_scenario, shield_command

    spec = read_scenario(open_actor(ACTOR))
    plain = PolicyRunner(ACTOR, scenario=spec)
    empty = LaserScan(np.zeros(360), angle_min=0.0, angle_increment=2 * math.pi / 360, range_min=0.12, range_max=3.5)
    poses, goals = np.array([[1.0, 1.0, 0.0]]), np.array([[3.0, 1.0]])
    coming = np.array([[1.0, 0.6, 0.0, 0.2, 0.2]])  # from the right, 0.2 m off its disc, closing at 0.2 m/s
    v, w = plain.reset(empty, poses, goals)
    expected = shield_command(v, w, poses[0, :2], 0.0, coming, plain.lidar, plain.scan_angles, 3.5,
                              ShieldSettings(1.0, 0.05, 0.2, plain.v_max, plain.w_max, 0.1))
    assert expected != (v, w)
    shielded = PolicyRunner(ACTOR, mover_shield=1.0)
    assert shielded.reset(empty, poses, goals, movers=coming) == expected
    assert shielded.reset(empty, poses, goals, movers=np.zeros((0, 5))) == (v, w)  # nothing tracked: unchanged
    with pytest.raises(ValueError, match="mover shield .* pass movers"):
        shielded.reset(empty, poses, goals)
    with pytest.raises(ValueError, match="mover_shield must be a horizon > 0"):
        PolicyRunner(ACTOR, mover_shield=0.0)


def mover_ahead_scans(steps: int) -> list[LaserScan]:
    """LDS-01 scans of a robot held at (1, 1) heading +x, a mover of radius 0.2 coming at it
    from 0.8 m ahead at 0.2 m/s, nothing else in the arena."""
    from mrta.envs.lidar import Beams, Boxes, Circles, beam_angles, cast_rays

    a, none, out = beam_angles(360), torch.zeros(1, 0, 2), []
    for t in range(steps):
        mover = torch.tensor([[[1.8 - 0.02 * t, 1.0]]])
        ranges = cast_rays(torch.tensor([[[1.0, 1.0]]]), torch.zeros(1, 1), Circles(mover, torch.tensor([[0.2]]),
                           torch.ones(1, 1, 1, dtype=torch.bool)), Boxes(none, none, torch.zeros(1, 0),
                           torch.zeros(1, 0, dtype=torch.bool)), torch.ones(1, 1, dtype=torch.bool),
                           torch.tensor([5.0]), Beams(a.cos(), a.sin(), 0.12, 3.5))[0, 0].numpy()
        out.append(lds01(ranges, 3.5))
    return out


def test_runner_shield_on_its_own_scan_tracks_needs_no_movers():
    from mrta.deploy.runner import open_actor, read_scenario

    spec = read_scenario(open_actor(ACTOR))
    plain = PolicyRunner(ACTOR, scenario=spec)
    own = PolicyRunner(ACTOR, mover_shield=1.0, mover_shield_tracks="scan")
    assert not own.reads_tracks and own.own_tracks is not None
    poses, goals = np.array([[1.0, 1.0, 0.0]]), np.array([[3.0, 1.0]])
    changed = 0
    for t, scan in enumerate(mover_ahead_scans(20)):
        first = (plain.reset if t == 0 else plain.act)(scan, poses, goals)
        second = (own.reset if t == 0 else own.act)(scan, poses, goals)  # no movers= needed
        changed += first != second
        if t < 4:
            assert len(own.tracks) == 0 and first == second  # no scan of 4 periods earlier yet
    assert len(own.tracks) > 0 and changed > 0
    assert np.allclose(own.tracks[:, 2:4].mean(0), [-0.2, 0.0], atol=0.05)
    with pytest.raises(ValueError, match="mover_shield_tracks must be simulator or scan"):
        PolicyRunner(ACTOR, mover_shield=1.0, mover_shield_tracks="lidar")


def test_shipped_actor_runs_its_default_layers_with_no_arguments_and_no_movers():
    """``PolicyRunner(shipped)`` is the network under the four layers of its ``env.deploy``, the
    shield on its own scan tracks: the same commands as the explicit arguments, without movers."""
    from conftest import SHIPPED_ACTOR

    default = PolicyRunner(SHIPPED_ACTOR, robot=0)
    explicit = PolicyRunner(ACTOR, robot=0, stop_distance=0.005, mover_shield=1.0, stall_recovery=1.5,
                            held_goal_margin=0.01, mover_shield_tracks="scan")
    alone = PolicyRunner(ACTOR, robot=0)
    assert not default.reads_tracks and default.own_tracks is not None
    poses, goals = np.array([[1.0, 1.0, 0.0]]), np.array([[3.0, 1.0]])
    changed = 0
    for t, scan in enumerate(mover_ahead_scans(20)):
        out = [(r.reset if t == 0 else r.act)(scan, poses, goals) for r in (default, explicit, alone)]
        assert out[0] == out[1], f"step {t}"
        changed += out[0] != out[2]
    assert changed > 0  # the shield acted


def test_own_scan_tracks_with_nothing_in_view():
    """A scan without a candidate segment (nothing returns, or one return alone) leaves every
    track coasting and reports none."""
    from mrta.deploy.tracks import ScanTracks

    angles = np.arange(90) * (2 * math.pi / 90)
    tracks = ScanTracks(0.2, angles, 3.5, 0.1)
    lone = np.full(90, 3.5)
    lone[10] = 1.0
    for ranges in (np.full(90, 3.5), np.zeros(90), lone, np.full(90, 3.5)):
        assert tracks(np.array([1.0, 1.0]), 0.0, ranges, np.array([[1.0, 1.0]])).shape == (0, 5)


def test_replay_bag_applies_the_monitor_and_the_shield(tmp_path, episodes):
    """``stop_distance=``/``mover_shield=``/``held_goal_margin=``: the replayed commands are those
    of runners with the monitor, the shield (reading the bag's tracks) and the keep-out, and they
    change some of the policy's."""
    pytest.importorskip("rosbags")
    from rosbags.highlevel import AnyReader

    steps, robots = episodes[0], [f"tb3_{i}" for i in range(4)]
    write_bag(tmp_path / "episode", steps, robots)
    script = str(ROOT / "scripts" / "replay_bag.py")
    res = subprocess.run([sys.executable, script, f"bag={tmp_path / 'episode'}", f"policy={ACTOR}",
                          f"out={tmp_path / 'out'}", f"robots=[{','.join(robots)}]", "stop_distance=0.1",
                          "mover_shield=3.0", "held_goal_margin=0.01"], capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    sent: dict[str, list] = {f"/{ns}/cmd_vel": [] for ns in robots}
    with AnyReader([tmp_path / "out"]) as reader:
        for conn, _, raw in reader.messages():
            msg = reader.deserialize(raw, conn.msgtype)
            sent[conn.topic].append((msg.linear.x, msg.angular.z))
    runners = [PolicyRunner(ACTOR, robot=i, stop_distance=0.1, mover_shield=3.0, held_goal_margin=0.01)
               for i in range(4)]  # wide: both act
    changed = 0
    for k, st in enumerate(steps):
        for i, ns in enumerate(robots):
            step = runners[i].reset if k == 0 else runners[i].act
            expected = step(lds01(st.ranges[i], 3.5), st.poses, st.goals, movers=st.movers)
            np.testing.assert_allclose(sent[f"/{ns}/cmd_vel"][k], expected, atol=1e-6, err_msg=f"{ns} step {k}")
            changed += not np.allclose(expected, st.commands[i], atol=1e-6)
    assert changed > 0
    res = subprocess.run([sys.executable, script, f"bag={tmp_path / 'episode'}", f"policy={ACTOR}",
                          f"out={tmp_path / 'o2'}", "mover_shield=0"], capture_output=True, text=True, timeout=120)
    assert res.returncode == 2 and "mover_shield must be > 0" in res.stderr and not (tmp_path / "o2").exists()


def test_replay_bag_runs_the_shield_on_the_robots_own_scan_tracks(tmp_path, episodes):
    """``mover_shield_tracks=scan``: a bag with no tracks topic replays with the shield on, each
    command that of a runner tracking the movers from its own scans."""
    pytest.importorskip("rosbags")
    from rosbags.highlevel import AnyReader

    steps, robots = episodes[0], [f"tb3_{i}" for i in range(4)]
    write_bag(tmp_path / "episode", steps, robots, tracks=False)
    script = str(ROOT / "scripts" / "replay_bag.py")
    res = subprocess.run([sys.executable, script, f"bag={tmp_path / 'episode'}", f"policy={ACTOR}",
                          f"out={tmp_path / 'out'}", f"robots=[{','.join(robots)}]", "mover_shield=1.0",
                          "mover_shield_tracks=scan"], capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    sent: dict[str, list] = {f"/{ns}/cmd_vel": [] for ns in robots}
    with AnyReader([tmp_path / "out"]) as reader:
        for conn, _, raw in reader.messages():
            sent[conn.topic].append((lambda m: (m.linear.x, m.angular.z))(reader.deserialize(raw, conn.msgtype)))
    runners = [PolicyRunner(ACTOR, robot=i, mover_shield=1.0, mover_shield_tracks="scan") for i in range(4)]
    for k, st in enumerate(steps):
        for i, ns in enumerate(robots):
            expected = (runners[i].reset if k == 0 else runners[i].act)(lds01(st.ranges[i], 3.5), st.poses, st.goals)
            np.testing.assert_allclose(sent[f"/{ns}/cmd_vel"][k], expected, atol=1e-6, err_msg=f"{ns} step {k}")


def test_runner_recovers_from_a_stall_as_the_env_does():
    """The runner's ``StallTurn`` and the env's ``StallRecovery`` give the same commands on a
    robot that alternates between creeping, standing still and moving on; ``PolicyRunner``
    applies it to the policy's command."""
    from mrta.deploy import runner as deploy
    from mrta.envs import recovery

    assert (deploy.STALL_SECONDS, deploy.STALL_RADIUS) == (recovery.STALL_SECONDS, recovery.STALL_RADIUS)
    rng = np.random.default_rng(1)
    env_side = recovery.StallRecovery(1, 1, seconds=0.7, turn_rate=0.91, dt=0.1, device="cpu")
    ours = deploy.StallTurn(0.7, 0.91, 0.1)
    pos = np.array([1.0, 1.0])
    env_side.reset(torch.tensor([0]), torch.tensor(pos, dtype=torch.float32).view(1, 1, 2))
    ours.reset(pos)
    turns = 0
    for t in range(400):
        pos = pos + (rng.normal(0, 0.03, 2) if (t // 60) % 2 else rng.normal(0, 0.002, 2))  # moving / creeping
        pos = pos.astype(np.float32).astype(np.float64)  # the same numbers on both sides
        scan = rng.uniform(0.2, 3.5, 90).astype(np.float32)
        v, w = float(rng.uniform(0, 0.26)), float(rng.uniform(-1.8, 1.8))
        a, b = env_side(torch.tensor([[v]]), torch.tensor([[w]]), torch.tensor(pos, dtype=torch.float32).view(1, 1, 2),
                        torch.tensor([[True]]), torch.tensor(scan).view(1, 1, -1))
        got = ours(v, w, pos, scan)
        assert got == pytest.approx((float(a), float(b)), abs=1e-6)
        turns += got[0] == 0.0
    assert turns >= 7 * 3  # several turns of 7 steps
    still = LaserScan(np.full(360, 1.0), angle_min=0.0, angle_increment=2 * math.pi / 360, range_min=0.12, range_max=3.5)
    poses, goals = np.array([[1.0, 1.0, 0.0]]), np.array([[3.0, 1.0]])
    plain, recovering = PolicyRunner(ACTOR), PolicyRunner(ACTOR, stall_recovery=0.5)
    cmds = [plain.reset(still, poses, goals)] + [plain.act(still, poses, goals) for _ in range(25)]
    rec = [recovering.reset(still, poses, goals)] + [recovering.act(still, poses, goals) for _ in range(25)]
    assert rec[:19] == cmds[:19] and rec[24:] == cmds[24:]  # the pose never changes: a stall at the 20th command
    assert all(c[0] == 0.0 and abs(c[1]) == pytest.approx(0.5 * plain.w_max) for c in rec[19:24])
    with pytest.raises(ValueError, match="stall_recovery must be a turn time > 0"):
        PolicyRunner(ACTOR, stall_recovery=0.0)
