"""``model.memory: gru | lstm``: the learner's replay of each robot's sequence recomputes exactly
what the policy computed while acting (so PPO's ratio starts at 1), the bootstrap values
continue from the state after the step, and the option trains, evaluates and resumes as a
user runs it."""

from __future__ import annotations

import json

import pytest
import torch

from mrta.models.keys import MEMORY, STATE
from mrta.train.checkpoint import load
from mrta.train.cli import main
from mrta.train.config import load_train_config
from mrta.train.trainer import Trainer, prepare_run_dir

SHORT = ["env.scenario=full", "env.overrides.episode.t_max=1.2", "env.overrides.observation.lidar_bins=30",
         "env.num_envs=4", "collector.frames_per_batch=64"]  # 16 steps per arena, resets inside batches


@pytest.fixture(scope="module", params=["gru", "lstm"])
def collected(request, tmp_path_factory):
    tmp = tmp_path_factory.mktemp(request.param)
    cfg = load_train_config(["preset=smoke", f"runs_dir={tmp}", "exp_name=m", f"model.memory={request.param}", *SHORT])
    tr = Trainer(cfg, prepare_run_dir(cfg)[0])
    batches = [b.clone() for b, _ in zip(tr.collector, range(3), strict=False)]
    tr.close()
    yield tr, batches
    tr.lock.release()


def test_replayed_sequences_equal_what_the_policy_computed_while_acting(collected):
    tr, batches = collected
    data = batches[1].clone()  # starts mid-episode: the stored state at t = 0 is not zero
    assert (data[STATE][:, 0] != 0).any() and data["next", "done"].any()
    with torch.no_grad():
        tr.rollout_values(data)
        tr.gae(data)
    seq = tr.sequences(data)
    acting = seq["active"].squeeze(-1)
    stored = seq["memory"][acting].clone()
    stored_value = seq["state_value"][acting].clone()
    with torch.no_grad():
        replayed = tr.replay(seq)
        torch.testing.assert_close(replayed[MEMORY], stored, rtol=1e-5, atol=1e-5)
        value = tr.model.get_value_head()(replayed)["agents", "state_value"]
        torch.testing.assert_close(value, stored_value, rtol=1e-5, atol=1e-5)
        out = tr.loss(replayed)
    assert float(out["kl_approx"]) == pytest.approx(0.0, abs=1e-6)  # new and old log-probs agree


def test_bootstrap_values_continue_from_the_state_after_the_step(collected):
    tr, batches = collected
    data, following = batches[1].clone(), batches[2]
    with torch.no_grad():
        tr.rollout_values(data)
    last = data["next", "agents", "state_value"][:, -1]  # computed from the state after the step
    carried = ~data["next", "done"][:, -1].squeeze(-1)  # arenas whose episode goes on into the next batch
    assert carried.any()
    acted = following["agents", "state_value"][:, 0] * following["agents", "slot_active"][:, 0]
    torch.testing.assert_close(last[carried], acted[carried], rtol=1e-5, atol=1e-5)


def test_a_recurrent_policy_trains_under_a_curriculum_evaluates_and_resumes(tmp_path):
    args = ["preset=smoke", f"runs_dir={tmp_path}", "exp_name=gru", "model.memory=gru", "curriculum=default"]
    assert main(args) == 0
    ckpt = tmp_path / "gru" / "checkpoints" / "last.pt"
    state = load(ckpt)
    assert any(k.startswith("module.0.module.1.rnn") for k in state["model"])
    assert state["curriculum"] is not None
    assert main([*args, "resume=auto", "collector.total_frames=768"]) == 0
    resumed = load(ckpt)
    assert resumed["counters"]["frames"] == 768 and resumed["curriculum"]["stage"] == state["curriculum"]["stage"]
    from mrta.eval.cli import main as eval_main

    out = tmp_path / "eval"
    assert eval_main([f"checkpoint={ckpt}", "policy=checkpoint", "episodes=4", "num_envs=2", "seed=1001", f"out={out}",
                      "curriculum=default", "stage=one_robot_empty"]) == 0
    assert json.loads((out / "report.json").read_text())["episodes"] == 4


@pytest.mark.parametrize("bad, message", [
    (["env.overrides.observation.history=2"], "needs observation.history: 1"),
    (["ppo.microbatch_size=64", "ppo.normalize_advantage=false"], "applies to model.memory: none"),
])
def test_bad_recurrent_configs_exit_2_naming_the_key(tmp_path, capsys, bad, message):
    assert main(["preset=smoke", f"runs_dir={tmp_path}", "exp_name=bad", "model.memory=gru", *bad]) == 2
    assert message in capsys.readouterr().err


def test_the_acting_state_is_reset_where_an_episode_starts():
    from mrta.envs import make_env
    from mrta.models import ObservationShapes, make_actor_critic
    from mrta.models.policy import recurrent_core_of

    env = make_env("full", num_envs=2)
    model = make_actor_critic(ObservationShapes.from_spec(env.observation_spec), memory="gru")
    core = recurrent_core_of(model)
    td = env.reset()
    with torch.no_grad():
        first = model(td.clone())
        later = td.clone()
        later["agents", "observation", "time"] = later["agents", "observation", "time"] + 0.1
        carried = model(later)  # same frame, a running episode: starts from the state before
        again = model(td.clone())  # clock at 0: a new episode
    assert (first[STATE] == 0).all() and (carried[STATE] != 0).any()
    torch.testing.assert_close(again["agents", "memory"], first["agents", "memory"])
    assert not torch.equal(carried["agents", "memory"], first["agents", "memory"])
    from torchrl.modules import GRUModule

    assert isinstance(core.rnn, GRUModule)


@pytest.mark.parametrize("fmt", ["onnx", "torchscript"])
def test_the_exported_recurrent_actor_drives_as_the_policy_in_the_simulator(tmp_path, fmt):
    """Export carries the state (recurrent_state in, next_recurrent_state out); the on-robot
    runner, from raw scans and poses, commands what the policy commands in the simulator."""
    import math

    import numpy as np
    from tensordict.nn import set_composite_lp_aggregate
    from torchrl.envs.utils import ExplorationType, set_exploration_type

    from mrta.deploy import LaserScan, PolicyRunner
    from mrta.envs import load_scenario
    from mrta.envs.env import MultiRobotEnv
    from mrta.eval.export import main as export_main
    from mrta.train.evaluate import load_policy

    args = ["preset=smoke", f"runs_dir={tmp_path}", "exp_name=gru", "model.memory=gru", "env.scenario=full",
            "env.overrides.observation.lidar_bins=90", "env.num_envs=4", "collector.frames_per_batch=128",
            "collector.total_frames=128", "env.deploy={}"]  # no layers: the runner commands the policy's bins
    assert main(args) == 0
    ckpt = tmp_path / "gru" / "checkpoints" / "last.pt"
    out = tmp_path / f"actor.{fmt}"
    assert export_main([f"checkpoint={ckpt}", f"format={fmt}", f"out={out}"]) == 0
    if fmt == "torchscript":  # the same bins and next state as the module it came from, from a non-zero state
        from mrta.eval.export import example_inputs, robot_actor
        from mrta.train.evaluate import load_model

        module = robot_actor(load_model(ckpt)[0])
        x = (*example_inputs(module.encoder.shapes, (1,)), torch.randn(1, 1, 1, 256))
        with torch.no_grad():
            want = module(*x)
        got = torch.jit.load(str(out))(*x)
        assert len(got) == 3 and [t.tolist() for t in got[:2]] == [t.tolist() for t in want[:2]]  # the bins
        assert torch.allclose(got[2], want[2], atol=1e-5) and not torch.equal(got[2], x[-1])  # the next state
        return
    policy, cfg, _ = load_policy(ckpt)
    env = MultiRobotEnv(load_scenario(cfg.env.scenario, **cfg.env.overrides), num_envs=1)
    env.set_seed(2)
    runners = [PolicyRunner(out, robot=i) for i in range(env.R)]
    td, checked = env.reset(), 0
    with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC), set_composite_lp_aggregate(False):
        for k in range(80):
            td = policy(td)
            w = env.world
            ranges = w.lidar()[0].numpy()
            poses = torch.cat((w.robot_pos[0], w.robot_yaw[0, :, None]), -1).numpy()
            acting = td["agents", "active"][0, :, 0]
            for i, r in enumerate(runners):
                scan = LaserScan(ranges[i], angle_min=0.0, angle_increment=2 * math.pi / 360, range_min=0.12, range_max=3.5)
                got = (r.reset if k == 0 else r.act)(scan, poses, w.goal_pos[0].numpy())
                if acting[i]:
                    want = r.twist(int(td["agents", "action", "linear"][0, i]), int(td["agents", "action", "angular"][0, i]))
                    assert np.allclose(got, want), f"robot {i} step {k}"
                    checked += 1
            td = env.step(td)["next"]
            if td["done"].item():
                break
    assert checked > 40 and (runners[0].state != 0).any()
