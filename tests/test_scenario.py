from pathlib import Path

import pytest
import yaml
from torchrl.envs.utils import check_env_specs

from mrta.envs import MultiRobotEnv, ScenarioError, SpawnError, load_scenario, make_env
from mrta.envs.scenario import SCENARIO_DIR, ScenarioSpec, to_dict

SHIPPED = sorted(p.stem for p in SCENARIO_DIR.glob("*.yaml"))


def test_shipped_scenarios_exist():
    assert {"full", "single", "paper"} <= set(SHIPPED)


@pytest.mark.parametrize("name", SHIPPED)
def test_check_env_specs_for_every_shipped_scenario(name):
    env = make_env(name, num_envs=3)
    env.set_seed(0)
    check_env_specs(env, seed=0)


def test_full_yaml_spells_out_the_defaults():
    """configs/scenarios/full.yaml documents every default; the two must not drift apart."""
    spec = load_scenario("full")
    assert to_dict(spec) == to_dict(ScenarioSpec(name="full"))


def test_every_yaml_key_has_a_comment():
    """Section headers aside, every key line explains itself."""
    for path in SCENARIO_DIR.glob("*.yaml"):
        for n, line in enumerate(Path(path).read_text().splitlines(), 1):
            if line.strip() and not line.strip().startswith("#") and not line.rstrip().endswith(":"):
                assert "#" in line, f"{path.name}:{n} has no comment: {line!r}"


@pytest.mark.parametrize(
    "overrides, match",
    [
        ({"robots": {"cont": 2}}, r"unknown key robots\.'?cont"),
        ({"lidar": {"beams": "many"}}, r"lidar.beams must be an integer"),
        ({"arena": {"size": -5.0}}, r"arena.size must be > 0"),
        ({"robots": {"count": 5}}, r"robots.count must be in \[1, robots.slots=4\]"),
        ({"goals": {"resample": "sometimes"}}, r"goals.resample must be one of"),
        ({"static_obstacles": {"circle_radius": [0.3, 0.1]}}, r"circle_radius must have low <= high"),
        ({"observation": {"lidar_bins": 7}}, r"observation.lidar_bins must divide"),
        ({"arena": {"size": 2.0}}, r"arena.size 2.0 m is too small"),
        ({"spawn": {"min_robot_goal_distance": 8.0}}, r"spawn.min_robot_goal_distance"),
        ({"episode": {"collision_rule": True}}, r"episode.collision_rule must be one of"),
        ({"wheels": 3}, r"unknown key 'wheels'"),
        ({"moving_obstacles": {"speed": [0.3, 0.1]}}, r"moving_obstacles.speed must have low <= high"),
        ({"moving_obstacles": {"speed": [-0.1, 0.2]}}, r"moving_obstacles.speed must be >= 0"),
        ({"moving_obstacles": {"speed": "fast"}}, r"moving_obstacles.speed must be a number"),
        ({"moving_obstacles": {"speed": [0.1, 0.2, 0.3]}}, r"moving_obstacles.speed must be a \[low, high\] pair"),
    ],
)
def test_bad_scenarios_name_the_field(overrides, match):
    with pytest.raises(ScenarioError, match=match):
        load_scenario("full", **overrides)


def test_unknown_scenario_name_lists_the_shipped_ones():
    with pytest.raises(ScenarioError, match="shipped"):
        load_scenario("fulll")


def test_yaml_file_and_dotted_overrides(tmp_path):
    path = tmp_path / "mine.yaml"
    path.write_text(yaml.safe_dump({"robots": {"count": 2}, "goals": {"count": 2}}))
    spec = load_scenario(path, **{"lidar.noise_std": 0.01})
    assert spec.name == "mine" and spec.robots.count == 2 and spec.lidar.noise_std == 0.01


def test_infeasible_spawn_fails_at_construction_not_in_a_loop():
    # passes the area estimate but cannot be placed: the goals must be far from every robot
    spec = load_scenario("full", spawn={"min_robot_goal_distance": 5.0, "rounds": 4})
    with pytest.raises(SpawnError, match="robot"):
        MultiRobotEnv(spec, num_envs=8)


def test_num_envs_must_be_positive():
    with pytest.raises(ValueError, match="num_envs"):
        make_env("single", num_envs=0)


def test_numpy_numbers_are_values_and_numpy_bools_are_not_numbers():
    import numpy as np

    spec = make_env("single", robots={"radius": np.float32(0.2)}, goals={"count": np.int64(1)}).spec
    assert spec.goals.count == 1 and type(spec.goals.count) is int and type(spec.robots.radius) is float
    with pytest.raises(ValueError, match="goals.count must be an integer"):
        make_env("single", goals={"count": np.bool_(True)})
