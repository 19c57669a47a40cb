"""The scan tracker (``robots.mover_shield_tracks: scan``): moving obstacles from a robot's own scans."""

import math

import numpy as np
import pytest
import torch
from conftest import MID, empty_env, place, step

from mrta.envs.lidar import Beams, Boxes, Circles, beam_angles, cast_rays
from mrta.envs.scenario import ScenarioError, load_scenario
from mrta.envs.shield import scan_returns
from mrta.envs.tracker import ScanTracker, in_free_space, segments

ANGLES = beam_angles(360).view(90, 4).mean(-1)  # the pooled bearings the layers read


def scan(robot, circles):
    """The 90-bin pooled scan ``[1, 1, 90]`` of a robot ``(x, y, yaw)`` in an empty 5 m arena with
    cylinders ``(x, y, r)``."""
    pos = torch.tensor([[robot[:2]]])
    yaw = torch.tensor([[robot[2]]])
    c = torch.tensor([[list(xy[:2]) for xy in circles]])
    r = torch.tensor([[xy[2] for xy in circles]])
    a = beam_angles(360)
    none = torch.zeros(1, 0, 2)
    ranges = cast_rays(pos, yaw, Circles(c, r, torch.ones(1, 1, len(circles), dtype=torch.bool)),
                       Boxes(none, none, torch.zeros(1, 0), torch.zeros(1, 0, dtype=torch.bool)),
                       torch.ones(1, 1, dtype=torch.bool), torch.tensor([5.0]), Beams(a.cos(), a.sin(), 0.12, 3.5))
    return pos, yaw, ranges.view(1, 1, 90, 4).amin(-1)


def tracker():
    return ScanTracker(1, 1, radius=0.2, angles=ANGLES, range_max=3.5, dt=0.1)


def run(robot_path, mover_path, static=()):
    """Tracks after each step of a robot and one mover of radius 0.2 along the given paths."""
    trk, out = tracker(), []
    for robot, mover in zip(robot_path, mover_path, strict=True):
        pos, yaw, ranges = scan(robot, [(*mover, 0.2), *static])
        out.append(trk(pos, yaw, ranges, pos, torch.ones(1, 1, dtype=torch.bool)))
    return out


def test_segments_cut_the_scan_where_returns_part_and_wrap_round():
    pts = torch.tensor([[0.0, 0], [0.05, 0], [2, 0], [2.05, 0], [5, 5], [0.0, 0.05]]).view(1, 6, 2)
    returns = torch.tensor([[True, True, True, True, False, True]])
    seg, ends = segments(pts, returns)
    assert ends.tolist() == [[False, True, False, True, True, False]]
    assert seg.tolist() == [[1, 1, 3, 3, 4, 1]]  # bin 5 joins bins 0 and 1 round the ring; bin 4 has no return
    seg, _ = segments(pts, torch.tensor([[True, True, True, True, False, False]]))
    assert seg.tolist() == [[1, 1, 3, 3, 4, 5]]


def test_static_things_are_never_in_former_free_space():
    robot_path = [(1.0 + 0.026 * t, 2.5, 0.1 * t) for t in range(30)]  # driving and turning
    static = [(2.5, 2.0, 0.2), (2.0, 3.4, 0.15)]
    prev = None
    for robot in robot_path:
        pos, yaw, ranges = scan(robot, static)
        if prev is not None:
            points, returns = scan_returns(pos, yaw, ranges, ANGLES, 3.5)
            assert not in_free_space(points, returns, prev[0], prev[1], prev[2], float(ANGLES[0]), 3.5).any()
        prev = (pos, yaw, ranges)
    out = run(robot_path, [(2.5, 2.0)] * 30, static=static[1:])  # the "mover" standing still
    assert not any(o.active.any() for o in out)


def test_a_mover_crossing_ahead_is_tracked_with_its_velocity():
    robot_path = [(1.0, 2.5, 0.0)] * 25
    mover_path = [(2.2, 1.8 + 0.02 * t) for t in range(25)]  # 1.2 m ahead, crossing at 0.2 m/s
    out = run(robot_path, mover_path)
    assert not out[0].active.any()  # one scan tells nothing of motion
    last = out[-1]
    on = last.active[0, 0]
    err = (last.pos[0, 0, on] - torch.tensor(mover_path[-1])).norm(dim=-1)
    assert on.any() and err.max() < 0.25  # its segment, and its leading returns alone (a second track ahead)
    k = err.argmin()
    assert err[k] < 0.04 and torch.allclose(last.vel[0, 0, on][k], torch.tensor([0.0, 0.2]), atol=0.04)
    assert (last.r[0, 0, on] == 0.2).all()


def test_a_teammate_is_not_a_mover_and_reset_forgets():
    # a teammate crossing ahead: its position is shared, so it is never reported
    trk = tracker()
    for t in range(20):
        mate = (2.2, 1.8 + 0.02 * t)
        pos, yaw, ranges = scan((1.0, 2.5, 0.0), [(*mate, 0.2)])
        team = torch.tensor([[[1.0, 2.5], list(mate)]])
        assert not trk(pos, yaw, ranges, team, torch.ones(1, 2, dtype=torch.bool)).active.any()
    trk = tracker()
    for t in range(20):
        pos, yaw, ranges = scan((1.0, 2.5, 0.0), [(2.2, 1.8 + 0.02 * t, 0.2)])
        out = trk(pos, yaw, ranges, pos, torch.ones(1, 1, dtype=torch.bool))
    assert out.active.any()
    trk.reset(torch.tensor([0]))
    assert not trk(pos, yaw, ranges, pos, torch.ones(1, 1, dtype=torch.bool)).active.any()


def test_uneven_bearings_are_refused():
    with pytest.raises(ValueError, match="evenly spaced"):
        ScanTracker(1, 1, radius=0.2, angles=torch.tensor([0.0, 0.1, 3.0]), range_max=3.5, dt=0.1)


def test_the_shield_on_scan_tracks_steps_out_of_a_movers_way():
    hits = []
    for horizon in (None, 1.0):
        env = empty_env(robots={"mover_shield": horizon, "mover_shield_tracks": "scan"},
                        observation={"lidar_bins": 90})
        place(env, robots=[(1.0, 2.5, math.pi / 2)], goals=[(4.0, 4.5)], moving=(2.5, 2.5, 0.2, -0.2, 0.0))
        hits.append(any(step(env, MID, MID)["agents", "collision"].any() for _ in range(60)))
    assert hits == [True, False]


def test_simulator_by_default_and_its_tracker_keys_do_not_mix_with_scan():
    assert load_scenario("full").robots.mover_shield_tracks == "simulator"
    with pytest.raises(ScenarioError, match="robots.mover_shield_tracks"):
        load_scenario("full", robots={"mover_shield_tracks": "radar"})
    for key, value in (("mover_shield_delay", 0.3), ("mover_shield_seen_only", True),
                       ("mover_shield_position_noise", 0.02)):
        with pytest.raises(ScenarioError, match=f"robots.{key}"):
            load_scenario("full", robots={"mover_shield_tracks": "scan", key: value})


def test_the_numpy_tracker_of_the_robot_runner_gives_the_same_tracks():
    import mrta.deploy.tracks as numpy_side
    import mrta.envs.tracker as torch_side
    from mrta.deploy.tracks import ScanTracks

    for name in ("JOIN", "PUSH", "SPREAD", "FREE", "GATE", "TRACK_GATE", "ALPHA", "BETA", "COAST", "CONFIRM", "NEAREST"):
        assert getattr(numpy_side, name) == getattr(torch_side, name), name
    ours, theirs = tracker(), ScanTracks(0.2, ANGLES.double().numpy(), 3.5, 0.1)
    reported = 0
    for t in range(40):  # a robot driving and turning past a static cylinder and two movers crossing
        robot = (1.0 + 0.02 * t, 2.5, 0.05 * t)
        movers = [(2.2, 1.6 + 0.02 * t, 0.2), (3.4 - 0.015 * t, 3.0, 0.2), (2.6, 3.2, 0.15)]
        pos, yaw, ranges = scan(robot, movers)
        if t == 25:
            ours.reset(torch.tensor([0]))
            theirs.reset()
        a = ours(pos, yaw, ranges, pos, torch.ones(1, 1, dtype=torch.bool))
        on = a.active[0, 0]
        mine = torch.cat((a.pos[0, 0, on], a.vel[0, 0, on]), -1).double().numpy()
        other = theirs(pos[0, 0].double().numpy(), float(yaw[0, 0]), ranges[0, 0].double().numpy(),
                       pos[0].double().numpy())
        assert other.shape == (len(mine), 5) and (other[:, 4] == 0.2).all()
        assert np.allclose(np.sort(other[:, :4], 0), np.sort(mine, 0), atol=1e-4)
        reported += len(mine)
    assert reported > 20  # both trackers followed the movers for most of the run
