"""The navground baselines (Hungarian + ORCA / HL / HRVO), the twist input, per-episode seeds and records."""

import json
import math
import sys

import numpy as np
import pytest
import torch
from conftest import empty_env, place

pytest.importorskip("navground")

from mrta.envs import make_env  # noqa: E402
from mrta.eval.cli import main as eval_main  # noqa: E402
from mrta.eval.navground import NavgroundPolicy, nearest_bins  # noqa: E402
from mrta.eval.runner import run_episodes  # noqa: E402


def drive(env, policy, steps):
    td = env.refresh()
    for _ in range(steps):
        nxt = env.step(policy(td))["next"]
        if nxt["done"].any():
            return nxt
        td = nxt
    return nxt


@pytest.mark.parametrize("name", ["orca", "hl", "hrvo"])
def test_one_robot_reaches_its_goal(name):
    env = empty_env()
    place(env, robots=[(1.0, 1.0, math.pi / 2)], goals=[(3.5, 2.5)])
    nxt = drive(env, NavgroundPolicy(env, name), 200)
    assert nxt["success"].item() and not nxt["agents", "collision"].any()


@pytest.mark.parametrize("scene", [{"box": (2.5, 2.5, 0.25, 0.25, 0.3)}, {"moving": (2.5, 4.0, 0.2, 0.0, -0.2)}])
def test_lidar_information_drives_around_what_the_scan_sees(scene):
    env = empty_env()
    place(env, robots=[(1.0, 2.5, 0.0)], goals=[(4.0, 2.5)], **scene)
    nxt = drive(env, NavgroundPolicy(env, "hl", info="lidar"), 300)
    assert nxt["success"].item() and not nxt["agents", "collision"].any()


def test_scan_perception_tracks_a_moving_cylinder():
    from mrta.eval.navground import ScanPerception

    env = empty_env()
    seen = ScanPerception(np.arange(360) * (2 * math.pi / 360), 3.5, 0.1)
    for k in range(4):  # a cylinder 1.5 m ahead moving +y at 0.2 m/s; the robot stands
        place(env, robots=[(1.0, 2.5, 0.0)], goals=[(4.0, 4.5)], moving=(2.5, 2.0 + 0.02 * k, 0.2, 0.0, 0.2))
        scan = env.world.lidar()[0, 0].numpy()
        points, movers = seen(scan, np.array([1.0, 2.5]), 0.0)
    assert len(movers) == 1
    centre, radius, vel = movers[0]
    assert np.allclose(vel, [0.0, 0.2], atol=0.06) and abs(centre[0] - 2.5) < 0.15
    assert len(points) > 0  # the walls


@pytest.mark.parametrize("name", ["orca", "hl"])
def test_two_robots_crossing_both_arrive_without_collision(name):
    env = empty_env(robots={"count": 2}, goals={"count": 2})
    # head-on along y = 2.5: each robot's goal lies behind the other
    place(env, robots=[(1.0, 2.5, 0.0), (4.0, 2.5, math.pi)], goals=[(4.2, 2.5), (0.8, 2.5)])
    nxt = drive(env, NavgroundPolicy(env, name), 400)
    assert nxt["success"].item() and not nxt["agents", "collision"].any()


def test_nearest_bins():
    lin = torch.linspace(-0.26, 0.26, 17).numpy()
    ang = torch.linspace(-1.82, 1.82, 17).numpy()
    twist = np.array([[[0.0, 0.0], [0.26, -1.82], [0.02, 0.12], [0.05, -0.5]]], dtype=np.float32)
    li, ai = nearest_bins(twist, lin, ang)
    assert li.tolist() == [[8, 16, 9, 10]]  # 0.02 -> 0.0325 (bin 9), 0.05 -> 0.065 (bin 10)
    assert ai.tolist() == [[8, 0, 9, 6]]  # 0.12 -> 0.2275, -0.5 -> -0.455 (bin 6)


def test_twist_replaces_the_bins_and_is_clipped():
    env = empty_env()
    place(env, robots=[(1.0, 1.0, 0.0)], goals=[(4.0, 4.0)])
    td = env.full_action_spec.zero()
    td["agents", "twist"] = torch.tensor([[[0.1, 5.0], [0.0, 0.0], [0.0, 0.0], [0.0, 0.0]]])
    env.step(td)
    assert env.world.robot_cmd[0, 0].tolist() == pytest.approx([0.1, 1.82])


def test_max_reverse_speed_maps_the_linear_bins():
    env = empty_env(robots={"max_reverse_speed": 0.0})
    place(env, robots=[(1.0, 1.0, 0.0)], goals=[(4.0, 4.0)])
    td = env.full_action_spec.zero()  # bin 0: standing still when forward-only
    env.step(td)
    assert env.world.robot_cmd[0, 0, 0].item() == 0.0
    td["agents", "action", "linear"][:] = 16
    env.step(td)
    assert env.world.robot_cmd[0, 0, 0].item() == pytest.approx(0.26)


def test_episodes_do_not_depend_on_the_arena_count_or_the_policy():
    runs = []
    for B, name in ((2, "hl"), (4, "orca")):
        env = make_env("full", num_envs=B, goals={"resample": "every_episode"}, episode={"t_max": 5.0})
        runs.append(run_episodes(env, NavgroundPolicy(env, name), episodes=4, seed=7).episodes)
    for a, b in zip(*runs, strict=True):
        assert a.index == b.index and a.layout_seed == b.layout_seed
        assert np.allclose(a.positions[0], b.positions[0]) and np.allclose(a.goals, b.goals)
        assert np.allclose(a.layout["circ_pos"], b.layout["circ_pos"])


def test_eval_cli_writes_breakdown_and_episode_records(tmp_path):
    out = tmp_path / "hl"
    args = ["policy=hl", "episodes=2", "num_envs=2", "seed=3", f"out={out}", "compile=false", "progress_bar=false",
            "plot_episodes=0", "gif_episodes=0"]
    assert eval_main(args) == 0
    report = json.loads((out / "report.json").read_text())
    assert set(report["collisions_by_cause"]) == {"robot", "moving_obstacle", "static_obstacle", "wall"}
    assert report["config"]["policy"] == "hl" and report["config"]["info"] == "privileged"
    lines = (out / "episodes.jsonl").read_text().splitlines()
    records = [json.loads(x) for x in lines]
    assert [r["index"] for r in records] == [0, 1]
    assert {"layout_seed", "success", "makespan", "goals_claimed", "collision_cause", "arrival_time"} <= set(records[0])
    assert len(records[0]["arrival_time"]) == 4


def test_navground_missing_names_the_extra(tmp_path, monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "navground", None)
    monkeypatch.setitem(sys.modules, "navground.core", None)
    assert eval_main(["policy=orca", f"out={tmp_path / 'x'}"]) == 2
    assert "mrta[baselines]" in capsys.readouterr().err
    assert not (tmp_path / "x").exists()


@pytest.mark.parametrize(
    ("args", "match"),
    [
        (["policy=hl", "navground.bogus=1"], "unknown key navground.'bogus'"),
        (["policy=hl", "navground.horizon=far"], "navground.horizon must be a number"),
        (["policy=hungarian", "navground.horizon=1"], "navground.* applies to policy=orca|hl|hrvo"),
    ],
)
def test_bad_navground_arguments_exit_2(tmp_path, capsys, args, match):
    assert eval_main([*args, f"out={tmp_path / 'x'}"]) == 2
    assert match in capsys.readouterr().err
    assert not (tmp_path / "x").exists()
