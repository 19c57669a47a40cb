"""The mover shield (``robots.mover_shield``): commands that a moving obstacle would run into replaced."""

import math

import pytest
import torch
from conftest import MID, empty_env, place, step

from mrta.envs.lidar import beam_angles
from mrta.envs.physics import MovingDiscs
from mrta.envs.scenario import ScenarioError, load_scenario
from mrta.envs.shield import DelayedMovers, candidates, predicted, shield

GRID = candidates(0.26, 1.82)


ANGLES = beam_angles(360)


def one_arena(mover_xy, mover_vel):
    """One robot at (1, 2.5) facing +y in an empty 5 m arena with one mover of radius 0.2; its
    scan sees nothing within range (3.5 m)."""
    movers = MovingDiscs(torch.tensor([[mover_xy]]), torch.tensor([[mover_vel]]), torch.tensor([[0.2]]),
                         torch.tensor([[True]]), torch.zeros(1, 1, 2))
    return torch.tensor([[[1.0, 2.5]]]), torch.tensor([[math.pi / 2]]), movers


def run(v, w, mover_xy, mover_vel, acting=True, ranges=None):
    pos, yaw, movers = one_arena(mover_xy, mover_vel)
    ranges = torch.full((1, 1, 360), 3.5) if ranges is None else ranges
    return shield(torch.tensor([[v]]), torch.tensor([[w]]), pos, yaw, torch.tensor([[acting]]), 0.2, movers,
                  ranges, ANGLES, 3.5, GRID, horizon=1.0, margin=0.05, dt=0.1)


def test_a_command_that_keeps_clear_of_the_movers_passes_unchanged():
    v, w = run(0.13, 0.4, (3.5, 2.5), (-0.2, 0.0))  # the mover is 2.1 m away: 1 s brings it 0.2 m
    assert (v.item(), w.item()) == (torch.tensor(0.13).item(), torch.tensor(0.4).item())


def test_standing_in_a_movers_path_is_replaced_by_a_way_out():
    v, w = run(0.0, 0.0, (1.55, 2.5), (-0.2, 0.0))  # 0.15 m apart, closing at 0.2 m/s
    assert v.item() != 0.0
    pos, yaw, movers = one_arena((1.55, 2.5), (-0.2, 0.0))
    from mrta.envs.shield import mover_clearance, paths
    own = mover_clearance(paths(pos[0], yaw[0], torch.zeros(1, 1), torch.zeros(1, 1), 10, 0.1), 0.2,
                          MovingDiscs(*(x[0:1] for x in movers)), 0.1)
    chosen = mover_clearance(paths(pos[0], yaw[0], v.view(1, 1), w.view(1, 1), 10, 0.1), 0.2,
                             MovingDiscs(*(x[0:1] for x in movers)), 0.1)
    assert own.item() < 0 < chosen.item()  # standing still it is hit within the horizon; the choice is clear


def test_the_way_out_keeps_clear_of_what_the_scan_sees():
    c = ANGLES.cos()
    wall_behind = torch.where(c < 0, (0.25 / -c).clamp(max=3.5), torch.tensor(3.5)).view(1, 1, 360)  # 5 cm gap
    coming = ((1.0, 3.1), (0.0, -0.2))  # a mover 0.2 m ahead (the robot faces +y), closing at 0.2 m/s
    assert run(0.0, 0.0, *coming)[0].item() < 0  # it backs away ...
    assert run(0.0, 0.0, *coming, ranges=wall_behind)[0].item() >= 0  # ... unless its scan shows a wall there


def test_a_robot_that_is_not_acting_is_left_alone():
    assert run(0.0, 0.0, (1.55, 2.5), (-0.2, 0.0), acting=False) == (torch.tensor([[0.0]]), torch.tensor([[0.0]]))


@pytest.mark.parametrize("backend", ["torch", "pymunk"])
def test_a_standing_robot_steps_out_of_a_movers_way(backend):
    if backend == "pymunk":
        pytest.importorskip("pymunk")
    hits = []
    for horizon in (None, 1.0):
        env = empty_env(robots={"mover_shield": horizon}, sim={"backend": backend})
        place(env, robots=[(1.0, 2.5, math.pi / 2)], goals=[(4.0, 4.5)], moving=(2.5, 2.5, 0.2, -0.2, 0.0))
        hits.append(any(step(env, MID, MID)["agents", "collision"].any() for _ in range(60)))
    assert hits == [True, False]


def test_delayed_movers_are_those_of_steps_calls_earlier_within_the_episode():
    def movers(t):  # [2 arenas, 1 mover] at x = t, moving at t / 10
        x = torch.full((2, 1, 2), float(t))
        return MovingDiscs(x, x / 10, torch.full((2, 1), 0.2), torch.ones(2, 1, dtype=torch.bool), torch.zeros(2, 1, 2))

    delayed = DelayedMovers(2, 2, "cpu")
    seen = []
    for t in range(6):
        if t == 4:
            delayed.reset(torch.tensor([1]))  # arena 1 starts a new episode at t = 4
        out, age = delayed(movers(t))
        assert torch.equal(out.vel, out.pos / 10) and torch.equal(out.r, movers(t).r)
        seen.append((out.pos[:, 0, 0].tolist(), age.tolist()))
    assert seen == [([0, 0], [0, 0]), ([0, 0], [1, 1]), ([0, 0], [2, 2]), ([1, 1], [2, 2]), ([2, 4], [2, 0]),
                    ([3, 4], [2, 1])]
    now = predicted(movers(3), torch.tensor([2.0, 0.0]))  # reported 2 s ago at 0.3 m/s / here and now
    assert now.pos[:, 0, 0].tolist() == pytest.approx([3.6, 3.0]) and torch.equal(now.vel, movers(3).vel)


@pytest.mark.parametrize("delay", [0.0, 0.3])
def test_the_shield_on_delayed_tracks_still_steps_out_of_a_movers_way(delay):
    env = empty_env(robots={"mover_shield": 1.0, "mover_shield_delay": delay})
    assert (env.layers.delayed is None) == (delay == 0.0)
    place(env, robots=[(1.0, 2.5, math.pi / 2)], goals=[(4.0, 4.5)], moving=(2.5, 2.5, 0.2, -0.2, 0.0))
    assert not any(step(env, MID, MID)["agents", "collision"].any() for _ in range(60))


def test_off_by_default_and_bad_values_are_named():
    assert load_scenario("full").robots.mover_shield is None
    with pytest.raises(ScenarioError, match="robots.mover_shield"):
        load_scenario("full", robots={"mover_shield": 0.0})
    with pytest.raises(ScenarioError, match="robots.mover_shield_margin"):
        load_scenario("full", robots={"mover_shield_margin": -0.1})
    assert load_scenario("full").robots.mover_shield_delay == 0.0
    with pytest.raises(ScenarioError, match="robots.mover_shield_delay"):
        load_scenario("full", robots={"mover_shield_delay": -0.1})


def test_numpy_runner_matches_the_simulator():
    from mrta.deploy.runner import ShieldSettings, shield_command
    from mrta.envs.shield import mover_clearance, paths, scan_clearance

    g = torch.Generator().manual_seed(0)
    n = 64
    pos = 1.0 + 3.0 * torch.rand(n, 1, 2, generator=g)
    yaw = 6.3 * torch.rand(n, 1, generator=g)
    mov = pos.squeeze(1).unsqueeze(1) + 0.5 * (torch.rand(n, 2, 2, generator=g) - 0.5)  # two movers close by
    vel = 0.4 * (torch.rand(n, 2, 2, generator=g) - 0.5)
    movers = MovingDiscs(mov, vel, torch.full((n, 2), 0.2), torch.ones(n, 2, dtype=torch.bool), torch.zeros(n, 2, 2))
    ranges = 0.3 + 3.3 * torch.rand(n, 1, 360, generator=g)
    v, w = 0.26 * torch.rand(n, 1, generator=g), 3.64 * (torch.rand(n, 1, generator=g) - 0.5)
    ours = shield(v, w, pos, yaw, torch.ones(n, 1, dtype=torch.bool), 0.2, movers, ranges, ANGLES, 3.5, GRID,
                  horizon=1.0, margin=0.05, dt=0.1)

    def score(i, cv, cw):  # the objective the shield maximises, for one robot and command
        p = paths(pos[i], yaw[i], torch.tensor([[cv]]), torch.tensor([[cw]]), 10, 0.1)
        m = MovingDiscs(*(x[i:i + 1] for x in movers))
        return min(mover_clearance(p, 0.2, m, 0.1).item(),
                   scan_clearance(p, pos[i], yaw[i], ranges[i], ANGLES, 3.5, 0.2).item())

    changed = 0
    for i in range(n):
        tracks = torch.cat((mov[i], vel[i], torch.full((2, 1), 0.2)), -1).double().numpy()
        theirs = shield_command(float(v[i, 0]), float(w[i, 0]), pos[i, 0].double().numpy(), float(yaw[i, 0]), tracks,
                                ranges[i, 0].double().numpy(), ANGLES.double().numpy(), 3.5,
                                ShieldSettings(1.0, 0.05, 0.2, 0.26, 1.82, 0.1))
        mine = (ours[0][i, 0].item(), ours[1][i, 0].item())
        changed += mine != (v[i, 0].item(), w[i, 0].item())
        assert theirs == pytest.approx(mine, abs=1e-6) or score(i, *theirs) == pytest.approx(score(i, *mine), abs=1e-4)
    assert changed > n // 4  # most of these robots needed the shield


def test_scan_clearance_is_the_smallest_norm_of_the_differences():
    from mrta.envs.shield import paths, scan_clearance

    g = torch.Generator().manual_seed(1)
    n = 16
    pos, yaw = 1.0 + 3.0 * torch.rand(n, 2, generator=g), 6.3 * torch.rand(n, generator=g)
    p = paths(pos, yaw, 0.52 * (torch.rand(n, 26, generator=g) - 0.5), 3.64 * (torch.rand(n, 26, generator=g) - 0.5),
              10, 0.1)
    ranges = 0.3 + 3.3 * torch.rand(n, 90, generator=g)
    ranges[:, ::3] = 3.5  # no return
    ranges[0] = 3.5  # a robot that sees nothing
    angles = beam_angles(90)
    bearing = yaw.unsqueeze(-1) + angles
    points = pos.unsqueeze(1) + ranges.unsqueeze(-1) * torch.stack((bearing.cos(), bearing.sin()), -1)
    d = (p.reshape(n, -1, 1, 2) - points.unsqueeze(1)).norm(dim=-1)
    seen = (ranges < 3.5 - 1e-4).unsqueeze(1)
    want = torch.where(seen, d, torch.inf).amin(-1).view(n, 26, 10).amin(-1) - 0.2
    got = scan_clearance(p, pos, yaw, ranges, angles, 3.5, 0.2)
    assert torch.equal(got, want)
    assert torch.isinf(got[0]).all() and torch.isfinite(got[1:]).all()


def test_seen_by_scan_reports_the_movers_the_scan_returns_from():
    from mrta.envs.shield import seen_by_scan

    pos, yaw, movers = one_arena((1.0, 3.5), (0.0, -0.2))  # 1 m straight ahead
    ahead = torch.where(ANGLES.abs() < 0.15, 0.8 / ANGLES.cos(), torch.tensor(3.5)).view(1, 1, 360)  # beams on its near side
    assert seen_by_scan(movers, pos, yaw, ahead, ANGLES, 3.5).tolist() == [[[True]]]
    empty = torch.full((1, 1, 360), 3.5)  # no return at all: out of range or hidden
    assert seen_by_scan(movers, pos, yaw, empty, ANGLES, 3.5).tolist() == [[[False]]]
    wall = torch.where(ANGLES.abs() < 0.15, 0.5 / ANGLES.cos(), torch.tensor(3.5)).view(1, 1, 360)  # something nearer
    assert seen_by_scan(movers, pos, yaw, wall, ANGLES, 3.5).tolist() == [[[False]]]
    gone = movers._replace(active=torch.tensor([[False]]))
    assert seen_by_scan(gone, pos, yaw, ahead, ANGLES, 3.5).tolist() == [[[False]]]


def test_the_shield_acts_only_on_the_movers_a_robot_knows_of():
    pos, yaw, movers = one_arena((1.55, 2.5), (-0.2, 0.0))  # 0.15 m apart, closing
    args = (torch.tensor([[0.0]]), torch.tensor([[0.0]]), pos, yaw, torch.tensor([[True]]), 0.2, movers,
            torch.full((1, 1, 360), 3.5), ANGLES, 3.5, GRID)
    kw = {"horizon": 1.0, "margin": 0.05, "dt": 0.1}
    default = shield(*args, **kw)
    assert default[0].item() != 0.0  # it steps out of the way
    assert shield(*args, **kw, known=torch.tensor([[[True]]])) == default
    assert shield(*args, **kw, known=torch.tensor([[[False]]])) == (torch.tensor([[0.0]]), torch.tensor([[0.0]]))


def test_the_shield_on_the_movers_its_scan_sees_still_steps_out_of_a_movers_way():
    env = empty_env(robots={"mover_shield": 1.0, "mover_shield_seen_only": True})
    place(env, robots=[(1.0, 2.5, math.pi / 2)], goals=[(4.0, 4.5)], moving=(2.5, 2.5, 0.2, -0.2, 0.0))
    assert not any(step(env, MID, MID)["agents", "collision"].any() for _ in range(60))
    assert load_scenario("full").robots.mover_shield_seen_only is False


def test_tracked_movers_carry_the_asked_error_and_none_by_default():
    from mrta.envs.shield import tracked

    n = 20000
    movers = MovingDiscs(torch.ones(n, 1, 2), torch.zeros(n, 1, 2), torch.full((n, 1), 0.2),
                         torch.ones(n, 1, dtype=torch.bool), torch.zeros(n, 1, 2))
    g = torch.Generator().manual_seed(0)
    assert tracked(movers, 0.0, 0.0, g) == movers
    out = tracked(movers, 0.05, 0.1, g)
    err_p, err_v = out.pos - movers.pos, out.vel - movers.vel
    assert abs(err_p.mean()) < 0.002 and err_p.std().item() == pytest.approx(0.05, rel=0.03)
    assert abs(err_v.mean()) < 0.004 and err_v.std().item() == pytest.approx(0.1, rel=0.03)
    assert torch.equal(out.r, movers.r) and torch.equal(out.active, movers.active)


def test_the_shield_on_noisy_tracks_still_steps_out_of_a_movers_way():
    env = empty_env(robots={"mover_shield": 1.0, "mover_shield_position_noise": 0.02, "mover_shield_velocity_noise": 0.05})
    place(env, robots=[(1.0, 2.5, math.pi / 2)], goals=[(4.0, 4.5)], moving=(2.5, 2.5, 0.2, -0.2, 0.0))
    assert not any(step(env, MID, MID)["agents", "collision"].any() for _ in range(60))
    for key in ("mover_shield_position_noise", "mover_shield_velocity_noise"):
        assert getattr(load_scenario("full").robots, key) == 0.0
        for bad in (-0.1, float("nan")):
            with pytest.raises(ScenarioError, match=f"robots.{key}"):
                load_scenario("full", robots={key: bad})
