"""The frame history stored once (mrta/train/history.py) gives exactly the environment's
materialised ``H``-frame observation: at acting time (``StackingPolicy``) and in the learner
(``FrameHistory``), across episode boundaries, partial resets and batch boundaries."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModuleBase
from torchrl.collectors import Collector

from mrta.envs import make_env
from mrta.models.policy import OBS
from mrta.train.history import HISTORY_KEYS, FrameHistory, StackingPolicy, episode_age

H, B, T, BATCHES = 6, 6, 4, 7  # T < H - 1: a stack reaches back over more than one batch
DT = 0.1
# short episodes: timeouts and collisions reset arenas at different steps
OVERRIDES = {"episode": {"t_max": 1.6}, "observation": {"lidar_bins": 30}}


class ScriptedActions(TensorDictModuleBase):
    """Acts the same random bins in every run (one draw per call), recording what it saw."""

    in_keys = [(*OBS, k) for k in (*HISTORY_KEYS, "time")]
    out_keys = [("agents", "action", "linear"), ("agents", "action", "angular")]

    def __init__(self) -> None:
        super().__init__()
        self.gen = torch.Generator().manual_seed(7)
        self.seen: list[TensorDict] = []

    def forward(self, td):
        shape = td.get(OBS).batch_size
        self.seen.append(td.get(OBS).select(*HISTORY_KEYS).clone())
        for key in self.out_keys:
            td.set(key, torch.randint(0, 17, shape, generator=self.gen))
        return td


def collect(history: int, policy) -> list[TensorDict]:
    env = make_env("full", num_envs=B, **{**OVERRIDES, "observation": {**OVERRIDES["observation"], "history": history}})
    collector = Collector(env, policy, frames_per_batch=B * T, total_frames=B * T * BATCHES, auto_register_policy_transforms=False)
    collector.set_seed(3)
    out = [batch.clone() for batch in collector]
    collector.shutdown()
    return out


@pytest.fixture(scope="module")
def runs():
    full_actor = ScriptedActions()
    full = collect(H, full_actor)
    frames_actor = ScriptedActions()
    frames = collect(1, StackingPolicy(frames_actor, H, DT))
    return full, frames, full_actor, frames_actor


def test_runs_have_partial_resets_and_long_episodes(runs):
    full, frames, _, _ = runs
    done = torch.cat([b["next", "done"].squeeze(-1) for b in full], dim=1)  # [B, steps]
    assert done.any(), "no episode ended"
    assert (done.sum(0) < B).any() and (done.sum(0) > 0).any(), "arenas always reset together"
    age = torch.cat([episode_age(b[OBS]["time"], DT) for b in frames], dim=1)
    assert (age >= H).any(), "no episode outlived the history"
    for a, b in zip(full, frames, strict=True):  # the same world in both runs
        assert torch.equal(a["next", "done"], b["next", "done"])
        torch.testing.assert_close(a[OBS]["lidar"][..., :1, :, :], b[OBS]["lidar"], rtol=0, atol=0)


def test_stacking_policy_sees_the_environments_stacks(runs):
    full, _, full_actor, frames_actor = runs
    assert len(full_actor.seen) == len(frames_actor.seen)
    steps = T * BATCHES
    for mine, env_stack in zip(frames_actor.seen[-steps:], full_actor.seen[-steps:], strict=True):
        for key in HISTORY_KEYS:
            assert torch.equal(mine[key], env_stack[key]), key


def test_learner_stacks_equal_the_environments_stacks(runs):
    full, frames, _, _ = runs
    history = FrameHistory(H, DT)
    R = full[0][OBS]["goals"].shape[2]
    for env_batch, batch in zip(full, frames, strict=True):
        history.extend(batch)
        a, t, r = torch.meshgrid(torch.arange(B), torch.arange(T), torch.arange(R), indexing="ij")
        a, t, r = a.flatten(), t.flatten(), r.flatten()
        mine = history.stack(a, t, r)
        every_robot = history.stack(a[::R], t[::R])
        nxt = history.stack_next(a[::R], t[::R], batch["next", *OBS][a[::R], t[::R]])
        for key in HISTORY_KEYS:
            assert torch.equal(mine[key], env_batch[OBS][key][a, t, r]), key
            assert torch.equal(every_robot[key], env_batch[OBS][key][a[::R], t[::R]]), key
            assert torch.equal(nxt[key], env_batch["next", *OBS][key][a[::R], t[::R]]), key


def test_the_first_batch_must_start_episodes():
    history = FrameHistory(3, DT)
    obs = TensorDict({k: torch.zeros(1, 2, 1, 1, 4) for k in HISTORY_KEYS}, batch_size=[1, 2, 1])
    obs["time"] = torch.full((1, 2, 1, 1), 0.5)
    with pytest.raises(ValueError, match="first batch"):
        history.extend(TensorDict({OBS: obs}, batch_size=[1, 2]))


def test_stacking_policy_refuses_stacked_input():
    policy = StackingPolicy(ScriptedActions(), 3, DT)
    td = make_env("full", num_envs=1, observation={"history": 2}).reset()
    with pytest.raises(ValueError, match="single frames"):
        policy(td)


def test_training_on_single_frames_equals_training_on_the_materialised_history(tmp_path):
    """One PPO update from the collected single frames (values, GAE, minibatches stacked by the
    trainer) equals the update from the environment's own ``H``-frame batch: same actions, same
    values, same losses, same weights after."""
    import copy

    from mrta.collectors import EnvFactory
    from mrta.train.config import load_train_config
    from mrta.train.trainer import Trainer, prepare_run_dir

    cfg = load_train_config(["preset=smoke", f"runs_dir={tmp_path}", "exp_name=frames", "env.scenario=full",
                             "env.overrides.episode.t_max=1.5", "env.overrides.observation.history=3",
                             "env.overrides.observation.lidar_bins=30", "env.num_envs=4", "collector.frames_per_batch=64"])
    tr = Trainer(cfg, prepare_run_dir(cfg)[0])
    assert tr.frames is not None and tr.env_factory.overrides["observation"]["history"] == 1
    start = copy.deepcopy((tr.model.state_dict(), tr.optim.state_dict()))
    torch.manual_seed(11)
    singles = [b.clone() for b, _ in zip(tr.collector, range(2), strict=False)]  # two batches: the second needs the tail
    tr.close()
    stacked_env = EnvFactory(cfg.env.scenario, tr.env_overrides, cfg.env.num_envs, "cpu", False)()
    assert stacked_env.base_env.spec.observation.history == 3
    materialised = Collector(stacked_env, tr.model, frames_per_batch=64, total_frames=-1, auto_register_policy_transforms=False)
    materialised.set_seed(cfg.seed)
    torch.manual_seed(11)
    stacks = [b.clone() for b, _ in zip(materialised, range(2), strict=False)]
    materialised.shutdown()
    assert stacks[1]["next", "done"].any() and stacks[1][OBS]["lidar"].shape[-3] == 3
    for a, b in zip(singles, stacks, strict=True):
        assert torch.equal(a["agents", "action", "linear"], b["agents", "action", "linear"])
        torch.testing.assert_close(a["agents", "state_value"], b["agents", "state_value"])

    def update(data, frames):
        tr.model.load_state_dict(start[0])
        tr.optim.load_state_dict(start[1])
        tr.frames = frames
        torch.manual_seed(5)
        metrics = [tr.update(d) for d in data]
        return metrics, {k: v.clone() for k, v in tr.model.state_dict().items()}

    from mrta.train.history import FrameHistory

    m_single, w_single = update(singles, FrameHistory(3, DT))
    m_stack, w_stack = update(stacks, None)
    for a, b in zip(m_single, m_stack, strict=True):
        for key in ("train/loss_objective", "train/loss_critic", "train/grad_norm"):
            assert a[key] == pytest.approx(b[key], rel=1e-4, abs=1e-6), key
    for key in w_single:
        torch.testing.assert_close(w_single[key], w_stack[key], rtol=1e-4, atol=1e-6)


def test_a_batch_that_does_not_continue_the_previous_one_is_refused(runs):
    _, frames, _, _ = runs
    history = FrameHistory(H, DT)
    history.extend(frames[0])
    ended = frames[0]["next", "done"][:, -1].flatten(1).any(-1)
    going = (~ended).nonzero().flatten()  # arenas whose episode runs on into the next batch
    assert len(going) >= 2
    order = torch.arange(B)
    order[going[0]], order[going[1]] = going[1], going[0]
    swapped = frames[1][order]  # two running arenas' rows exchanged
    with pytest.raises(ValueError, match="does not continue"):
        history.extend(swapped)


@pytest.mark.parametrize("extra", [["env.overrides.observation.history=3"], ["model.memory=gru"]])
def test_temporal_context_trains_with_worker_processes(tmp_path, extra):
    """Batches from two worker processes keep their arenas in the same rows from batch to batch
    (``FrameHistory`` refuses a batch that does not continue the previous one)."""
    from mrta.train.checkpoint import load
    from mrta.train.cli import main

    args = ["preset=smoke", f"runs_dir={tmp_path}", "exp_name=mp", "collector.num_workers=2", "env.overrides.episode.t_max=5.0",
            "collector.total_frames=768", *extra]
    assert main(args) == 0
    assert load(tmp_path / "mp" / "checkpoints" / "last.pt")["counters"]["iterations"] == 3
