"""The gymnasium adapter: registered on import, passes gymnasium's checker and torchrl's GymEnv."""

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import mrta  # noqa: F401  (registers the environment)
from mrta import GYM_ENV_ID as ENV_ID


def test_registered_and_passes_the_gymnasium_checker():
    env = gymnasium.make(ENV_ID, scenario="full", render_mode="rgb_array")
    check_env(env.unwrapped, skip_render_check=False)
    assert env.action_space.shape == (2, 4) and (env.action_space.nvec == 17).all()
    env.reset(seed=0)
    assert env.render().shape == (400, 400, 3)


def test_pymunk_backend_passes_the_gymnasium_checker():
    env = gymnasium.make(ENV_ID, scenario="full", sim={"backend": "pymunk"}, lidar={"beams": 36},
                         observation={"movers": 2})
    check_env(env.unwrapped)
    assert env.observation_space["movers"].shape == (4, 2, 4)
    obs, _ = env.reset(seed=1)
    obs, reward, *_ = env.step(env.action_space.sample())
    assert np.isfinite(reward)


def test_scenario_keyword_arguments_and_seeding():
    env = gymnasium.make(ENV_ID, scenario="full", robots={"count": 2}, goals={"count": 2})
    obs, _ = env.reset(seed=7)
    assert obs["active"].tolist() == [1, 1, 0, 0]
    again, _ = env.reset(seed=7)
    assert all(np.array_equal(obs[k], again[k]) for k in obs)
    obs, reward, terminated, truncated, info = env.step(np.full((2, 4), 8))
    assert isinstance(reward, float) and reward == pytest.approx(float(info["rewards"].sum()))
    assert info["rewards"][2:].tolist() == [0.0, 0.0]
    with pytest.raises(ValueError, match=r"shape \(2, 4\)"):
        env.step(np.zeros(4, dtype=np.int64))
    with pytest.raises(ValueError, match="integer bin indices"):
        env.step(np.full((2, 4), 0.5))


def test_unknown_keyword_is_a_type_error_and_a_bad_scenario_value_names_the_field():
    with pytest.raises(TypeError, match="unexpected keyword argument 'bogus'"):
        gymnasium.make(ENV_ID, bogus=1)
    with pytest.raises(mrta.envs.ScenarioError, match="robots.count"):
        gymnasium.make(ENV_ID, robots={"count": 9})


def test_torchrl_gymenv_wraps_it():
    from torchrl.envs import GymEnv
    from torchrl.envs.utils import check_env_specs

    env = GymEnv(ENV_ID, scenario="single")
    check_env_specs(env)
    assert env.rollout(4)["next", "reward"].shape == (4, 1)


def test_human_render_mode_goes_through_gymnasiums_window_wrapper():
    from mrta.envs.gym import MultiRobotGymEnv

    env = gymnasium.make(ENV_ID, render_mode="human")  # gymnasium wraps an rgb_array env itself
    assert isinstance(env, gymnasium.wrappers.HumanRendering) and env.unwrapped.render_mode == "rgb_array"
    with pytest.raises(ValueError, match="HumanRendering"):  # built directly, the error names it
        MultiRobotGymEnv(render_mode="human")
