"""The training pipeline as a user runs it: the real CLI with the smoke preset."""

import os
import re
import signal
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from conftest import train_then_sigterm

from mrta.config import ConfigError, nest, to_dict
from mrta.curriculum import EpisodeOutcomes
from mrta.host import cpu_times
from mrta.models.policy import encoder_of
from mrta.train.checkpoint import CheckpointManager, load
from mrta.train.cli import main
from mrta.train.config import TRAIN_DIR, TrainConfig, load_train_config

ROOT = Path(__file__).resolve().parents[1]


def smoke(tmp_path, *extra):
    return ["preset=smoke", f"runs_dir={tmp_path}", *extra]


def test_smoke_preset_runs_from_the_command_line(tmp_path):
    out = subprocess.run(
        [sys.executable, str(ROOT / "scripts" / "train.py"), *smoke(tmp_path, "exp_name=cli")],
        capture_output=True, text=True, timeout=300,
    )
    assert out.returncode == 0, out.stderr
    run = tmp_path / "cli"
    assert (run / "config.yaml").is_file()
    assert (run / "checkpoints" / "last.pt").is_file()
    csv = list(run.rglob("*.csv"))
    names = {p.stem for p in csv}
    logged = {"train/loss_objective", "train/success_rate", "train/fps", "train/lr", "train/collision_rate/moving_obstacle"}
    if cpu_times() is not None:  # Linux
        logged.add("time/cpu_steal")
    assert logged <= {
        str(p.relative_to(run / "logs" / "scalars").with_suffix("")) for p in csv
    }, names
    state = load(run / "checkpoints" / "last.pt")
    assert state["counters"]["frames"] == 512 and state["counters"]["iterations"] == 2


def test_periodic_validation_logs_eval_metrics_and_chooses_best(tmp_path, monkeypatch):
    args = smoke(tmp_path, "exp_name=val", "eval.every_frames=256", "eval.episodes=4", "eval.num_envs=2")
    assert main(args) == 0
    run = tmp_path / "val"
    events = (run / "events.log").read_text()
    assert events.count("validation at") == 2 and "seed 1001" in events
    rows = (run / "logs" / "scalars" / "eval" / "success_rate.csv").read_text().splitlines()
    assert [int(r.split(",")[0]) for r in rows] == [256, 512]
    assert (run / "checkpoints" / "best.pt").is_file()
    best = load(run / "checkpoints" / "best.pt")["counters"]
    assert best["best_success"] >= 0.0 and best["next_validation"] == 512
    # best.pt is the checkpoint of the best validation, not of the last one
    from mrta.train.trainer import Trainer

    rates = iter([0.5, 0.25])
    monkeypatch.setattr(Trainer, "validate", lambda self: {"eval/success_rate": next(rates)})
    assert main(smoke(tmp_path, "exp_name=val2", "eval.every_frames=256")) == 0
    best = load(tmp_path / "val2" / "checkpoints" / "best.pt")["counters"]
    assert best["best_success"] == 0.5 and best["frames"] == 256


@pytest.mark.parametrize("loss", ["ClipPPOLoss", "KLPENPPOLoss", "PPOLoss", "A2CLoss"])
def test_each_loss_runs_two_iterations(tmp_path, loss):
    assert main(smoke(tmp_path, f"exp_name={loss}", f"ppo.loss={loss}")) == 0
    state = load(tmp_path / loss / "checkpoints" / "last.pt")
    assert state["counters"]["iterations"] == 2 and state["counters"]["updates"] > 0


def test_bfloat16_precision_trains_with_float32_weights(tmp_path):
    from mrta.train.trainer import Trainer, prepare_run_dir

    cfg = load_train_config(smoke(tmp_path, "exp_name=bf16", "model.precision=bfloat16"))
    run_dir, _ = prepare_run_dir(cfg)
    seen = []
    trainer = Trainer(cfg, run_dir, callbacks=[lambda tr, data, m: seen.append(m)])
    assert trainer.compute_dtype == torch.bfloat16
    trainer.run()
    assert len(seen) == 2 and all(torch.isfinite(torch.tensor(m["train/loss_objective"])) for m in seen)
    state = load(run_dir / "checkpoints" / "last.pt")
    assert all(v.dtype == torch.float32 for v in state["model"].values() if v.is_floating_point())
    assert state["config"]["model"]["precision"] == "bfloat16"


def test_validation_judges_the_float32_policy_eval_py_runs(tmp_path, monkeypatch):
    """A bfloat16 run validates (and picks best.pt with) the float32 policy that scripts/eval.py
    and the exported actor run, not its bfloat16 acting copy."""
    import mrta.eval.runner as runner
    from mrta.train.evaluate import load_policy
    from mrta.train.trainer import Trainer, prepare_run_dir

    cfg = load_train_config(smoke(tmp_path, "exp_name=val32", "model.precision=bfloat16", "eval.episodes=2", "eval.num_envs=2"))
    run_dir, _ = prepare_run_dir(cfg)
    trainer = Trainer(cfg, run_dir)
    judged = []
    real = runner.run_episodes
    monkeypatch.setattr(runner, "run_episodes", lambda env, policy, **kw: judged.append(policy) or real(env, policy, **kw))
    trainer.validate()
    trainer.ckpt.save(trainer.state(), 0, periodic=False, best=False)
    eval_py, _, _ = load_policy(run_dir / "checkpoints" / "last.pt")
    obs = trainer._validation_env.reset()
    out = {name: p(obs.clone()) for name, p in (("judged", judged[0]), ("eval.py", eval_py), ("acting", trainer.policy))}
    logits = {name: torch.cat([v.flatten() for k, v in o.items(True, True) if "logits" in str(k)]) for name, o in out.items()}
    assert torch.equal(logits["judged"], logits["eval.py"])
    assert not torch.equal(logits["judged"], logits["acting"])  # the acting policy computes in bfloat16
    assert encoder_of(trainer.model).autocast_dtype == torch.bfloat16


def test_the_success_window_best_pt_is_judged_on_is_logged(tmp_path, monkeypatch):
    from mrta.train.trainer import Trainer, prepare_run_dir

    monkeypatch.setattr(Trainer, "BEST_WINDOW", 1)
    cfg = load_train_config(smoke(tmp_path, "exp_name=window"))
    run_dir, _ = prepare_run_dir(cfg)
    seen = []

    def last_episode(tr, data, m):  # with a window of one episode: the batch's last episode's success
        ended = EpisodeOutcomes.from_batch(data).success
        if len(ended):
            seen.append((m["train/success_rate_window"], float(ended[-1])))

    Trainer(cfg, run_dir, callbacks=[last_episode]).run()
    assert seen and all(window == last for window, last in seen)
    assert (run_dir / "logs" / "scalars" / "train" / "success_rate_window.csv").is_file()


def first_losses(tmp_path, name, between=lambda: None):
    """The first iteration's metrics of a smoke run; ``between`` runs after construction."""
    from mrta.train.trainer import Trainer, prepare_run_dir

    cfg = load_train_config(smoke(tmp_path, f"exp_name={name}", "collector.total_frames=256"))
    run_dir, _ = prepare_run_dir(cfg)
    seen = []
    trainer = Trainer(cfg, run_dir, callbacks=[lambda tr, data, m: seen.append(m)])
    between()
    trainer.run()
    return seen[0]


def test_same_seed_same_first_iteration(tmp_path):
    a, b = first_losses(tmp_path, "a"), first_losses(tmp_path, "b")
    for key in ("train/loss_objective", "train/loss_critic", "train/loss_entropy"):
        assert a[key] == b[key], key


def test_a_run_draws_from_its_own_stream_and_leaves_the_process_generators_alone(tmp_path):
    """Seeding is the trainer's, not the process's: the caller's generators are where they
    were after a run, and draws of other code between construction and ``run()`` change nothing."""
    import random

    import numpy as np

    torch.manual_seed(7)
    np.random.seed(7)
    random.seed(7)
    before = torch.get_rng_state(), np.random.get_state()[1].copy(), random.getstate()
    a = first_losses(tmp_path, "a")
    assert torch.equal(torch.get_rng_state(), before[0])
    assert (np.random.get_state()[1] == before[1]).all() and random.getstate() == before[2]
    b = first_losses(tmp_path, "b", between=lambda: (torch.rand(1000), np.random.rand(10), random.random()))
    for key in ("train/loss_objective", "train/loss_critic", "train/loss_entropy"):
        assert a[key] == b[key], key


def test_resume_continues_counters_optimizer_and_lr(tmp_path):
    args = smoke(tmp_path, "exp_name=res", "ppo.lr_decay=0.5", "ppo.lr_decay_steps=2")
    assert main(args) == 0
    first = load(tmp_path / "res" / "checkpoints" / "last.pt")
    assert main(smoke(tmp_path, "exp_name=res", "ppo.lr_decay=0.5", "ppo.lr_decay_steps=2",
                      "resume=auto", "collector.total_frames=1024")) == 0
    second = load(tmp_path / "res" / "checkpoints" / "last.pt")
    assert second["counters"]["frames"] == 1024 and second["counters"]["iterations"] == 4
    assert second["counters"]["updates"] == 2 * first["counters"]["updates"]
    assert second["scheduler"]["last_epoch"] == 2 * first["scheduler"]["last_epoch"]
    lr = second["optimizer"]["param_groups"][0]["lr"]
    assert lr == pytest.approx(3e-4 * 0.5 ** (second["counters"]["updates"] / 2))
    assert second["optimizer"]["state"][0]["step"] == 2 * first["optimizer"]["state"][0]["step"]


def test_resume_under_another_loss_is_one_line_and_leaves_no_directory(tmp_path, capsys):
    assert main(smoke(tmp_path, "exp_name=src")) == 0
    capsys.readouterr()
    ckpt = tmp_path / "src" / "checkpoints" / "last.pt"
    assert main(smoke(tmp_path, "exp_name=other", f"resume={ckpt}", "ppo.loss=KLPENPPOLoss")) == 2
    err = capsys.readouterr().err
    assert "does not fit this configuration" in err and len(err.strip().splitlines()) == 1, err
    assert not (tmp_path / "other").exists()  # the directory resume=PATH made is gone again
    before = ckpt.read_bytes()
    assert main(smoke(tmp_path, "exp_name=src", "resume=auto", "ppo.loss=KLPENPPOLoss")) == 2
    assert ckpt.read_bytes() == before  # an existing run stays as it was


def test_existing_run_directory_is_never_overwritten(tmp_path, capsys):
    assert main(smoke(tmp_path, "exp_name=keep")) == 0
    marker = tmp_path / "keep" / "checkpoints" / "last.pt"
    before = marker.stat().st_mtime_ns
    assert main(smoke(tmp_path, "exp_name=keep")) == 2
    assert "already exists" in capsys.readouterr().err
    assert marker.stat().st_mtime_ns == before


@pytest.mark.parametrize(
    "arg, match",
    [
        ("ppo.lrr=1", r"unknown key ppo.'lrr'"),
        ("ppo.lr=fast", r"ppo.lr must be a number"),
        ("ppo.gamma=1.5", r"ppo.gamma must be in"),
        ("collector.frames_per_batch=100", r"collector.frames_per_batch must be a positive multiple"),
        ("env.overrides.robots.count=9", r"env: robots.count"),
        ("env.deploy.robots.mover_shield_tracks=radar", r"env.deploy: robots.mover_shield_tracks"),
        ("preset=nope", r"preset 'nope'"),
        ("ppo.loss=NoSuchLoss", r"unknown loss"),
        ("justaword", r"not key=value"),
        ("eval.num_envs=3", r"eval.num_envs must be >= 1 and divide eval.episodes"),
        ("seed=-1", r"seed must be an integer in \[0, 2\*\*63\), got -1"),
        ("ppo.loss_kwargs.clip_epsilonn=0.1", r"unknown key ppo.loss_kwargs.clip_epsilonn for ClipPPOLoss"),
        ("eval.seed=1.5", r"eval.seed must be an integer"),
        ("eval.seed=-2", r"eval.seed must be an integer in \[0, 2\*\*63\), got -2"),
    ],
)
def test_bad_config_exits_nonzero_and_creates_nothing(tmp_path, capsys, arg, match):
    args = [arg, f"runs_dir={tmp_path}"] if arg.startswith("preset=") else [*smoke(tmp_path, "exp_name=bad"), arg]
    assert main(args) == 2
    err = capsys.readouterr().err
    assert "error" in err and re.search(match, err), err
    assert not (tmp_path / "bad").exists()


def test_a_run_that_fails_to_start_leaves_no_run_directory(tmp_path, capsys):
    """A check that only the trainer makes (the recurrent core against a frame stack) fails
    after the run directory exists: it goes again, so the corrected command is not refused."""
    args = [*smoke(tmp_path, "exp_name=late"), "model.memory=gru", "env.overrides.observation.history=3"]
    assert main(args) == 2
    assert "model.memory" in capsys.readouterr().err and not (tmp_path / "late").exists()
    (tmp_path / "file").write_text("x")
    assert main([*smoke(tmp_path, "exp_name=f"), f"runs_dir={tmp_path / 'file'}"]) == 2
    assert "cannot create the run directory" in capsys.readouterr().err


@pytest.mark.parametrize("flat", [{"ppo": 1, "ppo.lr": 2}, {"ppo.lr": 2, "ppo": 1}, {"": None, ".": None}])
def test_a_value_and_a_section_at_one_key_is_a_config_error(flat):
    with pytest.raises(ConfigError, match="conflict"):
        nest(flat)


def test_nest_leaves_the_callers_dicts_alone():
    flat = {"ppo": {"lr": 1}, "ppo.gamma": 0.9}
    assert nest(flat) == {"ppo": {"lr": 1, "gamma": 0.9}} and flat["ppo"] == {"lr": 1}


def test_unknown_loss_is_a_config_error():
    from mrta.train.losses import loss_class

    with pytest.raises(ConfigError, match="unknown loss"):
        loss_class("NoSuchLoss")


def test_nan_guard_stops_with_a_clear_message_and_keeps_the_checkpoint(tmp_path):
    from mrta.train.trainer import Trainer, TrainingDiverged, prepare_run_dir

    cfg = load_train_config(smoke(tmp_path, "exp_name=nan", "collector.total_frames=768", "ppo.epochs=1", "ppo.minibatch_size=512"))
    run_dir, _ = prepare_run_dir(cfg)

    class Poisoned(torch.nn.Module):
        """The real loss, with a NaN objective from its second call on."""

        def __init__(self, loss):
            super().__init__()
            self.inner, self.calls = loss, 0

        def forward(self, batch):
            out = self.inner(batch)
            self.calls += 1
            if self.calls > 1:
                out["loss_objective"] = out["loss_objective"] * float("nan")
            return out

    def poison(trainer, data, metrics):
        if not isinstance(trainer.loss, Poisoned):
            trainer.loss = Poisoned(trainer.loss)

    with pytest.raises(TrainingDiverged, match="non-finite"):
        Trainer(cfg, run_dir, callbacks=[poison]).run()
    state = load(run_dir / "checkpoints" / "last.pt")
    assert state["counters"]["iterations"] == 2  # the diverged third iteration left nothing
    assert all(torch.isfinite(v).all() for v in state["model"].values() if v.is_floating_point())


def test_atomic_save_survives_sigkill_mid_write(tmp_path):
    """A process killed while it writes a checkpoint leaves the previous one whole: the child saves
    once, then is killed inside its second save (held in its fsync, the new file written but not
    yet renamed)."""
    target = tmp_path / "ckpt.pt"
    code = (
        f"import os, sys, time, torch; sys.path.insert(0, {str(ROOT)!r})\n"
        "from mrta.train.checkpoint import atomic_save\n"
        f"atomic_save({{'x': torch.ones(1_000_000)}}, {str(target)!r})\n"
        "def held(fd): print('in fsync', flush=True); time.sleep(600)\n"
        "os.fsync = held\n"
        f"atomic_save({{'x': torch.zeros(3)}}, {str(target)!r})\n"
    )
    proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    assert proc.stdout.readline().strip() == "in fsync"
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    assert load(target, required=())["x"].numel() == 1_000_000  # the first save, whole
    assert len(list(tmp_path.glob(".ckpt.pt.*.tmp"))) == 1  # the second one was cut off


def test_checkpoint_manager_keeps_the_last_k(tmp_path):
    m = CheckpointManager(tmp_path, keep_last=2)
    for f in (100, 200, 300):
        m.save({"f": torch.tensor(f)}, f, periodic=True, best=f == 200)
    assert [p.name for p in m.periodic()] == ["ckpt_000000000200.pt", "ckpt_000000000300.pt"]
    assert load(m.latest(), required=())["f"] == 300 and load(tmp_path / "best.pt", required=())["f"] == 200


def test_presets_spell_out_every_key():
    """default.yaml documents every default; paper.yaml follows Table 1."""
    import yaml

    default = load_train_config(["preset=default"])
    assert to_dict(default) == to_dict(TrainConfig())
    paper = load_train_config(["preset=paper"]).ppo
    assert (paper.gamma, paper.epochs, paper.clip_epsilon, paper.critic_coeff, paper.entropy_coeff, paper.lr,
            paper.lr_decay, paper.lr_decay_steps, paper.minibatch_size) == (0.95, 5, 0.2, 0.5, 0.01, 1e-5, 0.96, 1000, 4096)
    for path in TRAIN_DIR.glob("*.yaml"):
        for n, line in enumerate(path.read_text().splitlines(), 1):
            if line.strip() and not line.strip().startswith("#") and not line.rstrip().endswith(":"):
                assert "#" in line, f"{path.name}:{n}"
        yaml.safe_load(path.read_text())


def test_two_worker_processes(tmp_path):
    """MultiSyncCollector with shared-memory weight sync, through the real CLI entry point."""
    assert main(smoke(tmp_path, "exp_name=mw", "collector.num_workers=2", "env.num_envs=4")) == 0
    state = load(tmp_path / "mw" / "checkpoints" / "last.pt")
    assert state["counters"]["frames"] == 512


@pytest.mark.slow
def test_learning_check_single_robot_within_ten_minutes(tmp_path):
    """docs/learning-check.md: the default preset, one robot, one goal, no obstacles; 10 minutes
    of training, then >= 90% success over 200 deterministic episodes from an unseen seed."""
    from mrta.config import merge
    from mrta.envs import make_env
    from mrta.eval.runner import PROTOCOLS
    from mrta.train.evaluate import evaluate, load_policy

    cmd = [sys.executable, str(ROOT / "scripts" / "train.py"), "preset=default", "exp_name=learn", f"runs_dir={tmp_path}",
           "env.scenario=single", "collector.total_frames=20000000", "logger.progress_bar=false",
           "checkpoint.every_frames=100000"]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        proc.wait(timeout=600)
    except subprocess.TimeoutExpired:
        proc.terminate()  # the 10 minutes are up; last.pt is whatever was written atomically
        proc.wait()
    policy, cfg, _ = load_policy(tmp_path / "learn" / "checkpoints" / "last.pt")
    env = make_env(cfg.env.scenario, num_envs=50, **merge(dict(cfg.env.overrides), PROTOCOLS["independent"]))
    report = evaluate(policy, env, episodes=200, seed=12345)
    assert report["success_rate"] >= 0.9, report


def test_ppo_critic_reuses_the_actor_trunk_and_still_trains_it(tmp_path):
    """The PPO loss gets the value head only; its critic loss equals the full critic's and its
    gradient reaches the shared trunk."""
    from mrta.train.losses import make_loss
    from mrta.train.trainer import Trainer, prepare_run_dir

    cfg = load_train_config(smoke(tmp_path, "exp_name=share", "collector.total_frames=256"))
    run_dir, _ = prepare_run_dir(cfg)
    tr = Trainer(cfg, run_dir)
    data = next(iter(tr.collector))
    tr.close()
    with torch.no_grad():
        for root in (data, data["next"]):
            tr.values(root)
        tr.gae(data)
    flat = data["agents"][data["agents", "active"].squeeze(-1)]
    from tensordict import TensorDict

    batch = TensorDict({"agents": flat}, batch_size=flat.batch_size)
    shared = tr.loss(batch.clone())
    full = make_loss("ClipPPOLoss", tr.policy, tr.critic, ppo=cfg.ppo)(batch.clone())
    assert torch.allclose(shared["loss_critic"], full["loss_critic"], atol=1e-6)
    trunk = encoder_of(tr.model).trunk[0].weight
    (grad,) = torch.autograd.grad(shared["loss_critic"], trunk)
    assert grad.abs().sum() > 0


def test_sigterm_stops_after_the_iteration_with_a_checkpoint(tmp_path):
    """`timeout`, a cluster scheduler or `kill` end the run cleanly: last.pt holds the last iteration."""
    args = smoke(tmp_path, "exp_name=term", "collector.total_frames=100000000", "checkpoint.every_frames=100000000")
    returncode, out, err = train_then_sigterm(args, tmp_path / "term")
    assert returncode == 0, err
    assert "stopped by SIGTERM" in out
    state = load(tmp_path / "term" / "checkpoints" / "last.pt")
    assert state["counters"]["frames"] >= 256 and state["counters"]["frames"] % 256 == 0
    assert main([*args, "resume=auto", f"collector.total_frames={state['counters']['frames'] + 256}"]) == 0


@pytest.mark.parametrize("n, size, count", [(1025, 1024, 1), (16385, 1024, 16), (1500, 1024, 1), (1600, 1024, 2),
                                           (16900, 1024, 17), (3, 1024, 1), (1024, 1024, 1)])
def test_minibatches_have_one_shape_and_use_every_sample(n, size, count):
    from mrta.train.trainer import minibatches

    parts = minibatches(n, size)
    assert len(parts) == count
    assert {len(p) for p in parts} == {min(n, size)}  # one shape: no tiny remainder, no new kernels
    for p in parts:
        assert len(set(p.tolist())) == len(p)  # distinct samples within a minibatch
    used = set(torch.cat(parts).tolist())
    assert used <= set(range(n)) and len(used) >= min(count * size, n)  # nothing left out when the epoch is longer


def test_padded_length_is_the_next_power_of_two():
    from mrta.train.trainer import padded_length

    assert [padded_length(n) for n in (1, 2, 3, 4, 5, 512, 513)] == [1, 2, 4, 4, 8, 512, 1024]


def test_rollout_values_equal_the_critic_on_every_step_and_next_observation(tmp_path):
    """Values reused from collection (and shifted for the next observations) are what the
    critic computes on the batch, including across episode ends (1 s episodes: resets in the
    batch) and for unused slots (0)."""
    from mrta.train.trainer import Trainer, prepare_run_dir

    cfg = load_train_config(smoke(tmp_path, "exp_name=values", "collector.total_frames=512",
                                  "env.overrides.episode.t_max=1.0", "env.overrides.robots.count=3"))
    run_dir, _ = prepare_run_dir(cfg)
    tr = Trainer(cfg, run_dir)
    data = next(iter(tr.collector))
    tr.close()
    assert data["next", "done"][:, :-1].any()  # resets inside the batch
    want = data.clone()
    with torch.no_grad():
        for root in (want, want["next"]):
            tr.values(root)
        tr.rollout_values(data)
    for key in [("agents", "state_value"), ("next", "agents", "state_value")]:
        assert torch.allclose(data[key], want[key], atol=1e-5), key
    assert (data["agents", "state_value"][~data["agents", "slot_active"]] == 0).all()


def test_training_scopes_its_log_prob_setting_and_leaves_the_process_alone(tmp_path):
    """The trainer needs one log-prob per action head; it sets that for its own calls only."""
    from tensordict.nn import composite_lp_aggregate, set_composite_lp_aggregate

    with set_composite_lp_aggregate(True):
        assert main(smoke(tmp_path, "exp_name=lp")) == 0
        assert composite_lp_aggregate() is True


def test_microbatches_take_the_same_gradient_step_as_the_whole_minibatch(tmp_path):
    """ppo.microbatch_size splits each minibatch's forward/backward; the summed gradient, the
    logged losses and the weights after the update are those of the whole minibatch."""
    import copy

    from mrta.train.trainer import Trainer, prepare_run_dir

    common = ["collector.total_frames=256", "ppo.normalize_advantage=false", "env.overrides.robots.count=1"]
    cfg = load_train_config(smoke(tmp_path, "exp_name=whole", *common))
    tr = Trainer(cfg, prepare_run_dir(cfg)[0])
    data = next(iter(tr.collector))
    tr.close()
    start = copy.deepcopy((tr.model.state_dict(), tr.optim.state_dict()))
    results = []
    for micro in (0, 48):  # 48 does not divide the 128-step minibatch: unequal parts
        tr.cfg = load_train_config(smoke(tmp_path, "exp_name=whole", *common, f"ppo.microbatch_size={micro}"))
        tr.model.load_state_dict(start[0])
        tr.optim.load_state_dict(start[1])
        torch.manual_seed(3)
        metrics = tr.update(data.clone())
        results.append((metrics, {k: v.clone() for k, v in tr.model.state_dict().items()}))
    (m_whole, w_whole), (m_micro, w_micro) = results
    for key in ("train/loss_objective", "train/loss_critic", "train/loss_entropy", "train/grad_norm"):
        assert m_micro[key] == pytest.approx(m_whole[key], rel=1e-4, abs=1e-6), key
    for key in w_whole:
        torch.testing.assert_close(w_micro[key], w_whole[key], rtol=1e-4, atol=1e-6)


def test_microbatches_refuse_per_minibatch_advantage_normalisation(tmp_path):
    with pytest.raises(ConfigError, match="ppo.microbatch_size.*normalize_advantage"):
        load_train_config(smoke(tmp_path, "ppo.microbatch_size=64"))


def test_init_from_starts_a_fine_tune_from_a_checkpoints_weights(tmp_path, capsys):
    from mrta.train.trainer import Trainer, prepare_run_dir

    assert main(smoke(tmp_path, "exp_name=base", "env.scenario=full", "collector.total_frames=256")) == 0
    path = tmp_path / "base" / "checkpoints" / "last.pt"
    base = load(path)
    movers = ["env.scenario=full", "env.overrides.observation.movers=2", "collector.total_frames=256"]
    cfg = load_train_config(smoke(tmp_path, "exp_name=ft", f"init_from={path}", *movers))
    with Trainer(cfg, prepare_run_dir(cfg)[0]) as tr:  # built, never run: leaving the block closes it
        start = {k: v.clone() for k, v in tr.model.state_dict().items()}
    Trainer(cfg, tr.run_dir).close()  # the run lock was released: a second trainer takes it
    trunk = "module.0.module.trunk.0.weight"
    for name, p in base["model"].items():
        if name != trunk:
            assert torch.equal(start[name], p), name
    w = start[trunk]  # trunk input: lidar 128, goals 64, others 64, movers 32, time 1
    assert torch.equal(w[:, :256], base["model"][trunk][:, :256]) and torch.equal(w[:, -1], base["model"][trunk][:, -1])
    assert w.shape[1] == 257 + 32 and not w[:, 256:288].any()
    assert main(smoke(tmp_path, "exp_name=ft2", f"init_from={path}", *movers)) == 0  # the command line
    tuned = load(tmp_path / "ft2" / "checkpoints" / "last.pt")
    assert tuned["counters"]["frames"] == 256 and tuned["observation_shapes"]["movers"] == 2  # its own counters
    assert tuned["model"][trunk][:, 256:288].any()  # the mover columns learn
    assert main(smoke(tmp_path, "exp_name=nope", "init_from=no/such.pt")) == 2
    assert "no/such.pt: no such file" in capsys.readouterr().err and not (tmp_path / "nope").exists()
    assert main(smoke(tmp_path, "exp_name=other", f"init_from={path}", "env.scenario=full",
                      "env.overrides.observation.lidar_bins=45")) == 2
    err = capsys.readouterr().err
    assert "init_from=" in err and "differ beyond added tracked movers" in err and len(err.strip().splitlines()) == 1
