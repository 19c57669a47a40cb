"""Simulation: scenario spec, batched world, lidar, rewards and the TorchRL environment."""

from mrta.envs.actions import ACTION_BINS, ACTION_KEYS, action_to_unit, bin_speeds
from mrta.envs.env import MultiRobotEnv, make_env
from mrta.envs.physics import CONTACT_CAUSES
from mrta.envs.rewards import REWARD_TERMS, RewardInputs, register_reward_term
from mrta.envs.scenario import ScenarioError, ScenarioSpec, load_scenario
from mrta.envs.spawn import SpawnError

__all__ = [
    "ACTION_BINS",
    "ACTION_KEYS",
    "CONTACT_CAUSES",
    "REWARD_TERMS",
    "MultiRobotEnv",
    "RewardInputs",
    "ScenarioError",
    "ScenarioSpec",
    "SpawnError",
    "action_to_unit",
    "bin_speeds",
    "load_scenario",
    "make_env",
    "register_reward_term",
]
