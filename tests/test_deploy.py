"""The on-robot runner: from raw scans (ROS conventions) and poses only, the same observation
and the same actions as the policy inside the simulator, on recorded episodes."""

import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

ort = pytest.importorskip("onnxruntime")

from mrta.deploy import LaserScan, PolicyRunner, ScanResampler  # noqa: E402
from mrta.envs import make_env  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
ACTOR = ROOT / "pretrained" / "mrta_full_task_actor.onnx"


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


def run_episodes(seed: int, episodes: int, scan_fn) -> tuple[int, int]:
    """Steps checked and claims seen: the env runs the ONNX actor on its own observation; every
    robot's runner gets only the raw scan, the poses and the goals, and must agree."""
    env = make_env("full", num_envs=1, **{"robots.max_reverse_speed": 0.0, "observation.lidar_bins": 90})
    env.set_seed(seed)
    session = ort.InferenceSession(str(ACTOR), providers=["CPUExecutionProvider"])
    names = [i.name for i in session.get_inputs()]
    runners = [PolicyRunner(ACTOR, robot=i) for i in range(env.R)]
    checked = claims = 0
    for _ in range(episodes):
        td = env.reset()
        ranges, poses, goals = raw_inputs(env.world)
        for i, r in enumerate(runners):
            r.reset(scan_fn(ranges[i]), poses, goals)
        for _ in range(1200):
            obs = td["agents", "observation"]
            lin, ang = torch.zeros(1, env.R, dtype=torch.long), torch.zeros(1, env.R, dtype=torch.long)
            for i, r in enumerate(runners):
                mine = {k: obs[k][0, i].numpy() for k in names}
                for k in names:  # the runner's observation is the env's
                    np.testing.assert_allclose(r.last_observation[k].astype(np.float32), mine[k].astype(np.float32),
                                               rtol=1e-4, atol=2e-3, err_msg=f"robot {i} {k}")
                a, b = session.run(None, {k: v[None] for k, v in mine.items()})
                lin[0, i], ang[0, i] = int(a[0]), int(b[0])
            td["agents", "action", "linear"], td["agents", "action", "angular"] = lin, ang
            nxt = env.step(td)["next"]
            claims += int(nxt["agents", "reached_goal"].sum())
            if nxt["done"].item():
                break
            ranges, poses, goals = raw_inputs(env.world)
            got = [r.act(scan_fn(ranges[i]), poses, goals) for i, r in enumerate(runners)]
            acting_next = nxt["agents", "active"][0, :, 0]
            # the runner answers for the step that follows: compare once the env has chosen it
            td = nxt
            obs = td["agents", "observation"]
            for i, r in enumerate(runners):
                if acting_next[i]:
                    a, b = session.run(None, {k: obs[k][0, i].numpy()[None] for k in names})
                    assert got[i] == r.twist(int(a[0]), int(b[0])), f"robot {i} step {checked}"
                else:
                    assert got[i] == (0.0, 0.0)
            checked += 1
    return checked, claims


def test_runner_chooses_the_policys_actions_from_raw_lds01_scans_and_poses():
    checked, claims = run_episodes(seed=5, episodes=2, scan_fn=lambda r: lds01(r, 3.5))
    assert checked > 100 and claims >= 2  # long enough to see robots park on goals


def test_runner_reads_any_beam_count_and_angle_convention():
    checked, _ = run_episodes(seed=6, episodes=1, scan_fn=half_degree_clockwise)
    assert checked > 20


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
            "r.reset(scan, poses, goals); v, w = r.act(scan, poses, goals)\n"
            "assert 0.0 <= v <= 0.26 and abs(w) <= 1.82, (v, w)\nprint('ok')")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0 and out.stdout.strip() == "ok", out.stderr


def test_bad_inputs_are_named():
    r = PolicyRunner(ACTOR, robot=0)
    scan = LaserScan(np.zeros(360), 0.0, math.pi / 180, 0.12, 3.5)
    with pytest.raises(RuntimeError, match="reset"):
        r.act(scan, np.zeros((4, 3)), np.ones((4, 2)))
    with pytest.raises(ValueError, match="poses must hold 1 to 4"):
        r.reset(scan, np.zeros((5, 3)), np.ones((4, 2)))
    with pytest.raises(ValueError, match="goals must hold 1 to 4"):
        r.reset(scan, np.zeros((4, 3)), np.ones((0, 2)))
    with pytest.raises(ValueError, match="angle_increment"):
        r.reset(LaserScan(np.zeros(360), 0.0, 0.0, 0.12, 3.5), np.zeros((4, 3)), np.ones((4, 2)))
