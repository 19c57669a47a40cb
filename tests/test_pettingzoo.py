"""The PettingZoo ParallelEnv adapter: PettingZoo's API test, torchrl's wrapper, and agents
leaving as they park."""

import numpy as np
import pytest
import torch

pytest.importorskip("pettingzoo")

from pettingzoo.test import parallel_api_test  # noqa: E402

from mrta.envs.pettingzoo import MultiRobotParallelEnv, parallel_env  # noqa: E402


def test_passes_the_pettingzoo_parallel_api_test():
    parallel_api_test(parallel_env("full", **{"episode.t_max": 3.0}), num_cycles=100)
    parallel_api_test(parallel_env("full", **{"episode.t_max": 3.0, "observation.movers": 2}), num_cycles=30)


def test_agents_are_the_active_robots_and_observe_their_own_view():
    env = parallel_env("full", robots={"count": 2}, goals={"count": 2})
    obs, infos = env.reset(seed=4)
    assert env.possible_agents == ["robot_0", "robot_1", "robot_2", "robot_3"]
    assert env.agents == ["robot_0", "robot_1"] and set(obs) == set(infos) == {"robot_0", "robot_1"}
    full = env._td["agents", "observation"]  # the TorchRL environment's [1, R, ...] entries
    for i, a in enumerate(env.agents):
        assert env.observation_space(a).contains(obs[a])
        np.testing.assert_array_equal(obs[a]["lidar"], full["lidar"][0, i].numpy())
        np.testing.assert_array_equal(obs[a]["goal_mask"], full["goal_mask"][0, i].numpy().astype(np.int8))
    with pytest.raises(KeyError, match="no action for live agent"):
        env.step({"robot_0": np.array([0, 8])})
    with pytest.raises(ValueError, match="shape \\(2,\\)"):
        env.step({"robot_0": np.array([0]), "robot_1": np.array([0, 8])})
    with pytest.raises(KeyError, match="unknown agent"):
        env.step({**{a: np.array([0, 8]) for a in env.agents}, "robot_9": np.array([0, 8])})
    with pytest.raises(KeyError, match="unknown agent"):
        env.observation_space("nobody")


def test_a_robot_that_parks_on_its_goal_leaves_the_agents():
    """Robot 0 is put next to a goal, faces it and drives; it terminates on arrival while
    robot 1 (standing still) stays live."""
    env = parallel_env("full", robots={"count": 2}, goals={"count": 2}, static_obstacles={"circles": 0, "boxes": 0},
                       moving_obstacles={"count": 0})
    env.reset(seed=0)
    w = env.env.world
    w.robot_pos[0, 0] = w.goal_pos[0, 0] - torch.tensor([0.3, 0.0])
    w.robot_yaw[0, 0] = 0.0
    env.env.refresh()
    ahead, stop = np.array([16, 8]), np.array([8, 8])  # full speed straight; 0 m/s (symmetric bins)
    for _ in range(5):
        obs, rew, term, trunc, info = env.step({"robot_0": ahead, "robot_1": stop})
        if term["robot_0"]:
            break
    assert term["robot_0"] and info["robot_0"]["reached_goal"] and not term["robot_1"]
    assert env.agents == ["robot_1"] and rew["robot_0"] > 50  # the goal reward
    parked = w.robot_pos[0, 0].clone()
    obs, rew, *_ = env.step({"robot_1": stop, "robot_0": ahead})  # a dead agent's action is ignored
    assert torch.equal(w.robot_pos[0, 0], parked) and set(obs) == set(rew) == {"robot_1"}


def test_torchrl_pettingzoo_wrapper_passes_check_env_specs():
    from torchrl.envs import PettingZooWrapper
    from torchrl.envs.utils import check_env_specs

    env = PettingZooWrapper(MultiRobotParallelEnv("full", **{"episode.t_max": 2.0}), use_mask=True, seed=0)
    assert list(env.group_map) == ["robot"]
    check_env_specs(env, seed=0)
    td = env.rollout(30, break_when_any_done=False)  # through at least one episode end and reset
    assert td["next", "robot", "reward"].shape == (30, 4, 1)


def test_render_returns_an_rgb_frame():
    env = MultiRobotParallelEnv("full", render_mode="rgb_array")
    env.reset(seed=1)
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3
    assert MultiRobotParallelEnv("full").render() is None
    with pytest.raises(ValueError, match="render_mode"):
        MultiRobotParallelEnv("full", render_mode="human")
    with pytest.raises(TypeError, match="unexpected keyword argument 'bogus'"):
        MultiRobotParallelEnv("full", bogus=1)
