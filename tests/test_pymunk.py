"""The pymunk backend against the torch backend: same episodes, same motion without contact,
same lidar, collisions on the same control step."""

import math

import pytest
import torch
from conftest import MAX, MID, act, empty_env, place
from torchrl.envs.utils import check_env_specs

from mrta.envs import MultiRobotEnv, load_scenario
from mrta.envs.pymunk_backend import PymunkBackend
from mrta.envs.sim import World
from mrta.envs.torch_backend import TorchBackend

BACKENDS = ("torch", "pymunk")


def pair(**overrides):
    """The same hand-made situation on both backends."""
    return {b: empty_env(**overrides, sim={"backend": b}) for b in BACKENDS}


def test_backend_is_chosen_by_the_scenario():
    env = empty_env(sim={"backend": "pymunk"})
    assert isinstance(env.world.backend, PymunkBackend)
    assert isinstance(empty_env().world.backend, TorchBackend)


def test_pymunk_refuses_a_gpu_device():
    spec = load_scenario("single", sim={"backend": "pymunk"})
    with pytest.raises(ValueError, match="pymunk runs on the CPU"):
        World(spec, 1, device="cuda")


def test_a_seed_gives_both_backends_the_same_episodes():
    worlds = {}
    for b in BACKENDS:
        env = MultiRobotEnv(load_scenario("full", sim={"backend": b}, lidar={"beams": 36}), num_envs=3)
        env.set_seed(11)
        env.reset()
        worlds[b] = env.world
    for name in ("robot_pos", "robot_yaw", "goal_pos", "circ_pos", "box_pos", "box_yaw", "mov_pos", "mov_vel"):
        assert torch.equal(getattr(worlds["torch"], name), getattr(worlds["pymunk"], name)), name


def test_free_motion_agrees_within_1cm_and_1deg_after_100_steps():
    envs = pair(arena={"size": 20.0}, robots={"count": 3}, goals={"count": 3}, lidar={"beams": 8},
                spawn={"max_robot_goal_distance": None})
    robots = [(5.0, 5.0, 0.3), (10.0, 12.0, -2.0), (15.0, 6.0, 2.5)]
    goals = [(19.0, 19.0), (1.0, 19.0), (19.0, 1.0)]  # out of reach in 10 s
    for env in envs.values():
        place(env, robots=robots, goals=goals)
    g = torch.Generator().manual_seed(0)
    for _ in range(100):
        lin, ang = torch.randint(11, 17, (3,), generator=g), torch.randint(0, 17, (3,), generator=g)
        lin, ang = torch.cat((lin, torch.tensor([MID]))), torch.cat((ang, torch.tensor([MID])))
        outs = {b: env.step(act(env, lin, ang))["next"] for b, env in envs.items()}
        for out in outs.values():
            assert not out["agents", "collision"].any() and not out["done"].any()
    wt, wp = envs["torch"].world, envs["pymunk"].world
    moved = (wt.robot_pos[0, :3] - torch.tensor([r[:2] for r in robots])).norm(dim=-1)
    assert (moved > 0.3).all()  # they did drive
    assert (wt.robot_pos[0, :3] - wp.robot_pos[0, :3]).norm(dim=-1).max() < 0.01
    dyaw = torch.remainder(wt.robot_yaw[0, :3] - wp.robot_yaw[0, :3] + math.pi, 2 * math.pi) - math.pi
    assert dyaw.abs().max() < math.radians(1.0)


def test_lidar_agrees_within_1cm_except_grazing_beams():
    worlds = {}
    for b in BACKENDS:
        env = MultiRobotEnv(load_scenario("full", sim={"backend": b}), num_envs=4)
        env.set_seed(5)
        env.reset()
        worlds[b] = env.world
    ranges_t, ranges_p = worlds["torch"].lidar(), worlds["pymunk"].lidar()
    active = worlds["torch"].robot_active
    assert (ranges_t[active] < 3.5).any()  # the scene has something to see
    off = (ranges_t - ranges_p).abs() > 0.01
    # A beam may disagree only where it grazes an edge: its neighbour reads a depth jump.
    jump = (ranges_t - ranges_t.roll(1, -1)).abs().maximum((ranges_t - ranges_t.roll(-1, -1)).abs())
    assert not (off & (jump < 0.05)).any()
    grazing = int(off.sum())
    assert grazing <= 0.005 * int(active.sum()) * ranges_t.shape[-1], f"{grazing} grazing beams"
    assert (ranges_p[~active] == 0).all()


def first_collision(env, linear, angular, steps=60):
    for k in range(steps):
        out = env.step(act(env, linear, angular))["next"]
        if out["agents", "collision"].any():
            return k, out
    return None, out


@pytest.mark.parametrize(
    "situation",
    [
        {"robots": [(0.6, 2.5, math.pi)]},  # into the west wall
        {"robots": [(2.5, 4.3, math.pi / 2 - 0.3)]},  # the north wall at an angle
        {"robots": [(1.0, 2.5, 0.0)], "circle": (1.9, 2.6, 0.3)},
        {"robots": [(1.0, 2.5, 0.2)], "box": (2.0, 2.5, 0.2, 0.4, 0.3)},
        {"robots": [(1.0, 2.5, 0.0)], "moving": (2.2, 2.5, 0.2, -0.2, 0.0)},  # moving obstacle hits the robot
    ],
    ids=["wall", "wall_at_angle", "circle", "box", "moving_obstacle"],
)
def test_contacts_are_reported_on_the_same_step_or_within_one(situation):
    linear = MID if "moving" in situation else MAX  # the moving obstacle comes to a robot standing still
    steps = {}
    for b, env in pair().items():
        place(env, goals=[(4.5, 0.5)], **situation)
        k, out = first_collision(env, linear, MID)
        assert k is not None, f"{b}: no collision"
        assert out["agents", "reward_terms", "collision"][0, 0, 0].item() == -100.0
        steps[b] = k
    assert abs(steps["torch"] - steps["pymunk"]) <= 1, steps


def test_two_robots_driven_into_each_other_collide_on_the_same_step_or_within_one():
    steps = {}
    for b, env in pair(robots={"count": 2}, goals={"count": 2}).items():
        place(env, robots=[(1.5, 2.5, 0.1), (3.5, 2.6, math.pi)], goals=[(0.5, 0.5), (4.5, 4.5)])
        k, out = first_collision(env, MAX, MID)
        assert k is not None
        assert out["agents", "collision"][0, :2, 0].tolist() == [True, True]
        steps[b] = k
    assert abs(steps["torch"] - steps["pymunk"]) <= 1, steps


def test_a_wall_stops_a_robot_under_end_agent():
    """With contact physics the wall holds the robot: it never ends up inside it."""
    env = empty_env(sim={"backend": "pymunk"}, episode={"collision_rule": "end_agent"},
                    robots={"count": 2}, goals={"count": 2})
    place(env, robots=[(0.4, 2.5, math.pi), (2.5, 1.0, 0.0)], goals=[(4.5, 4.5), (4.0, 4.0)])
    k, out = first_collision(env, MAX, MID)
    assert k is not None and out["agents", "done"][0, 0].item() and not out["done"].item()
    assert env.world.robot_pos[0, 0, 0].item() >= 0.2 - 0.005  # radius 0.2 from the wall at x = 0
    x = env.world.robot_pos[0, 0, 0].item()
    env.step(act(env, MAX, MID))
    assert env.world.robot_pos[0, 0, 0].item() == pytest.approx(x, abs=5e-3)  # parked, not driving on


def test_check_env_specs_and_rollout_with_resets():
    env = MultiRobotEnv(load_scenario("full", sim={"backend": "pymunk"}, lidar={"beams": 36}), num_envs=2)
    env.set_seed(0)
    check_env_specs(env)
    td = env.rollout(40, break_when_any_done=False)
    assert td["next", "agents", "observation", "lidar"].isfinite().all()


def test_debug_picture(tmp_path):
    env = MultiRobotEnv(load_scenario("full", sim={"backend": "pymunk"}, lidar={"beams": 36}), num_envs=1)
    env.reset()
    ax = env.backend_picture(0)
    path = tmp_path / "space.png"
    ax.figure.savefig(path)
    assert path.stat().st_size > 1000
    assert len(ax.patches) + len(ax.lines) >= 4 + 4  # walls, robots, obstacles
    torch_env = MultiRobotEnv(load_scenario("full", lidar={"beams": 36}), num_envs=1)
    assert torch_env.backend_picture(0) is None  # the torch world's state is drawn by render()


def test_sim_parity_script(tmp_path, capsys):
    import json

    from mrta.eval import parity as mod

    out = tmp_path / "parity.json"
    assert mod.main(["scenario=single", "num_envs=2", "steps=30", "seed=2", f"out={out}"]) == 0
    summary = json.loads(out.read_text())
    assert summary["contact_free_arena_steps"] > 0
    assert summary["max_position_error_m"] < 0.01
    assert summary["lidar_beams_off_fraction"] < 0.01
    assert mod.main(["scenario=single", f"out={out}"]) == 2  # never over an existing file
    assert mod.main(["num_envs=0"]) == 2
    assert "num_envs" in capsys.readouterr().err
