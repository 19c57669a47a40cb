"""``model.critic: centralized``: a MAPPO-style value head (the robot's features and its
teammates' mean), the actor unchanged and decentralized."""

import pytest
import torch
from tensordict import TensorDict

from mrta.envs import make_env
from mrta.models import ObservationShapes, make_actor_critic
from mrta.models.keys import OBS, TEAM
from mrta.models.policy import TeamMean, loss_value_head
from mrta.train.cli import main
from mrta.train.config import load_train_config
from mrta.train.trainer import Trainer, prepare_run_dir


def test_team_mean_is_the_mean_of_the_other_robots_in_the_episode():
    h = torch.tensor([[[1.0], [3.0], [5.0], [100.0]]])  # robot 3 is not in the episode
    active = torch.tensor([[[True], [True], [True], [False]]])
    assert TeamMean()(h, active).flatten().tolist() == [4.0, 3.0, 2.0, 3.0]
    alone = TeamMean()(h[:, :1], active[:, :1])
    assert alone.flatten().tolist() == [0.0]


def test_the_value_sees_the_team_and_the_actions_do_not():
    env = make_env("full", num_envs=2)
    model = make_actor_critic(ObservationShapes.from_spec(env.observation_spec), critic="centralized")
    td = env.reset()
    with torch.no_grad():
        before = model(td.clone())
        other = td.clone()
        other[(*OBS, "lidar")][:, 1] = 0.5  # robot 1 sees something else
        after = model(other)
    logits = ("agents", "params", "linear", "logits")
    assert torch.equal(after[logits][:, 0], before[logits][:, 0])  # robot 0 acts on its own observation
    assert not torch.equal(after["agents", "state_value"][:, 0], before["agents", "state_value"][:, 0])


def test_the_learner_reads_the_team_as_collected(tmp_path):
    cfg = load_train_config(["preset=smoke", f"runs_dir={tmp_path}", "exp_name=c", "model.critic=centralized",
                             "env.scenario=full", "env.overrides.observation.lidar_bins=30", "env.num_envs=4",
                             "collector.frames_per_batch=64", "collector.total_frames=64"])
    tr = Trainer(cfg, prepare_run_dir(cfg)[0])
    data = next(iter(tr.collector))
    tr.close()
    acting = data["agents", "active"].squeeze(-1)
    flat = data["agents"][acting]
    assert (flat["team"] != 0).any()
    batch = TensorDict({"agents": flat.clone()}, batch_size=flat.batch_size)
    with torch.no_grad():
        tr.policy(batch)  # the actor writes the trunk output the loss's value head reads
        value = loss_value_head(tr.model)(batch)["agents", "state_value"]
    torch.testing.assert_close(value, flat["state_value"], rtol=1e-5, atol=1e-5)
    assert TEAM in batch.keys(True)
    tr.lock.release()
    assert main(["preset=smoke", f"runs_dir={tmp_path}", "exp_name=run", "model.critic=centralized"]) == 0


@pytest.mark.parametrize("bad", [["model.memory=gru"], ["ppo.loss=A2CLoss"]])
def test_centralized_critic_bad_combinations_exit_2(tmp_path, capsys, bad):
    assert main(["preset=smoke", f"runs_dir={tmp_path}", "exp_name=bad", "model.critic=centralized", *bad]) == 2
    assert "model.critic" in capsys.readouterr().err
