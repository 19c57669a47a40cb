import pytest
import torch
from tensordict import TensorDict

from mrta.envs import ScenarioError, make_env


def make():
    env = make_env("full", num_envs=4)
    env.set_seed(0)
    env.reset()
    return env


def test_stage_takes_effect_at_each_arenas_next_reset():
    env = make()
    env.set_stage({"robots": {"count": 2}, "goals": {"count": 2}, "episode": {"t_max": 30.0}}, stage_id=3)
    assert env.stage == 3
    td = env.rand_step(env.reset(TensorDict({"_reset": torch.tensor([[True], [False], [True], [False]])}, [4])))
    assert td["stage_id"][:, 0].tolist() == [3, 0, 3, 0]
    assert env.world.robot_active.sum(-1).tolist() == [2, 4, 2, 4]
    assert env.world.t_max.tolist() == [30.0, 120.0, 30.0, 120.0]
    env.reset()
    assert env.world.robot_active.sum(-1).tolist() == [2, 2, 2, 2]
    assert (env.world.stage_id == 3).all()


def test_stage_reward_weights_apply_per_arena():
    env = make()
    terms = {k: {"weight": 0.0} for k in ("distance", "heading", "obstacle", "others", "time")}
    env.set_stage({"reward": {"terms": terms}}, stage_id=1)
    env.reset(TensorDict({"_reset": torch.tensor([[True], [False], [False], [False]])}, [4]))
    td = env.rand_step(env.rand_action())
    motion = td["next", "agents", "reward"][..., 0] - td["next", "agents", "reward_terms", "collision"][..., 0]
    assert motion[0].abs().sum() == 0 and motion[1:].abs().sum() > 0


@pytest.mark.parametrize(
    "stage, match",
    [
        ({"static_obstacles": {"circles": 8, "boxes": 0}}, "exceeds the environment's 6 slots"),
        ({"lidar": {"beams": 180}}, "lidar cannot change"),
        ({"robots": {"slots": 3, "count": 3}}, "robots.slots cannot change"),
        ({"reward": {"terms": {"distance": {"weight": 1.0}}}}, "same terms"),
        ({"robots": {"count": 7}}, r"robots.count must be in"),
        ({"robots": {"max_linear_speed": 0.5}}, "robots.max_linear_speed cannot change"),
        ({"robots": {"mover_shield": 1.0}}, "robots.mover_shield cannot change"),
        ({"robots": {"stall_recovery": 1.5}}, "robots.stall_recovery cannot change"),
        ({"robots": {"held_goal_margin": 0.01}}, "robots.held_goal_margin cannot change"),
        ({"moving_obstacles": {"speed": 3.0}}, "episode.substeps"),
    ],
)
def test_bad_stages_are_rejected(stage, match):
    with pytest.raises(ScenarioError, match=match):
        make().set_stage(stage, stage_id=1)


def test_replay_draws_earlier_stages_at_the_requested_rate():
    env = make_env("full", num_envs=400)
    env.set_seed(1)
    one = {"robots": {"count": 1}, "goals": {"count": 1}, "static_obstacles": {"circles": 0, "boxes": 0},
           "moving_obstacles": {"count": 0}}
    two = {**one, "robots": {"count": 2}, "goals": {"count": 2}}
    terms = {k: {"weight": 0.0} for k in ("distance", "heading", "obstacle", "others", "time")}
    env.set_stage({**two, "reward": {"terms": terms}}, stage_id=2, replay={0: one}, replay_fraction=0.25)
    td = env.reset()
    sid = td["stage_id"][:, 0]
    assert set(sid.unique().tolist()) == {0, 2}
    assert 0.18 < (sid == 0).float().mean() < 0.32
    robots = env.world.robot_active.sum(-1)
    assert (robots[sid == 0] == 1).all() and (robots[sid == 2] == 2).all()
    # each arena carries the reward weights of the stage it drew
    assert (env.rewards.weights[sid == 2] == 0).all() and (env.rewards.weights[sid == 0] != 0).any()
    assert env.stage == 2


def test_replay_needs_an_earlier_stage_and_a_valid_fraction():
    with pytest.raises(ScenarioError, match="no earlier stage"):
        make().set_stage({}, stage_id=1, replay_fraction=0.2)
    with pytest.raises(ScenarioError, match=r"replay_fraction must be in \[0, 1\)"):
        make().set_stage({}, stage_id=1, replay={0: {}}, replay_fraction=1.0)
    with pytest.raises(ScenarioError, match="stage 0: lidar cannot change"):
        make().set_stage({}, stage_id=1, replay={0: {"lidar": {"beams": 180}}}, replay_fraction=0.2)
