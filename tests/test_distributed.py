"""collector.backend=ray: a local Ray instance, remote Collector actors, the same trainer."""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch
from conftest import train_then_sigterm

ray = pytest.importorskip("ray")

from mrta.train.checkpoint import load  # noqa: E402
from mrta.train.cli import main  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
SMOKE = ["preset=smoke", "collector.backend=ray", "ray.num_collectors=2", "logger.progress_bar=false",
         "logger.backend=csv"]


@pytest.fixture(scope="module")
def local_ray():
    """One local Ray instance for the tests that build collectors themselves (main() then joins it)."""
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    yield
    ray.shutdown()


def test_bad_ray_address_exits_2_and_creates_no_run_directory(tmp_path):
    for address, says in [("not an address", "must be null, auto, host:port"), ("127.0.0.1:1", "nothing answers")]:
        out = subprocess.run([sys.executable, str(ROOT / "scripts" / "train.py"), *SMOKE, f"runs_dir={tmp_path}", "exp_name=x",
                              f"ray.address={address}"], capture_output=True, text=True, timeout=120)
        assert out.returncode == 2, out.stderr
        assert out.stderr.strip().splitlines()[-1].startswith("mrta-train: error: ray.address:")
        assert says in out.stderr and "Traceback" not in out.stderr
        assert not any(tmp_path.iterdir())


def test_ray_settings_are_checked_before_anything_starts(tmp_path, capsys):
    assert main([*SMOKE, f"runs_dir={tmp_path}", "ray.num_collectors=0"]) == 2
    assert "ray.num_collectors" in capsys.readouterr().err
    assert main([*SMOKE, f"runs_dir={tmp_path}", "collector.num_workers=2"]) == 2
    assert "collector.num_workers" in capsys.readouterr().err
    assert main([*SMOKE, f"runs_dir={tmp_path}", "collector.frames_per_batch=24"]) == 2  # 8 arenas x 2 actors
    assert "env.num_envs x workers = 16" in capsys.readouterr().err
    assert not any(tmp_path.iterdir())


def test_smoke_run_on_ray_checkpoints_resumes_and_shuts_ray_down(tmp_path):
    """main() starts a local Ray instance sized to the run and stops it when the run ends."""
    args = [*SMOKE, f"runs_dir={tmp_path}", "exp_name=r", "collector.total_frames=512"]
    assert main(args) == 0
    assert not ray.is_initialized()
    assert load(tmp_path / "r" / "checkpoints" / "last.pt")["counters"]["frames"] == 512
    assert main([*args, "resume=auto", "collector.total_frames=768"]) == 0
    state = load(tmp_path / "r" / "checkpoints" / "last.pt")
    assert state["counters"]["frames"] == 768 and state["counters"]["iterations"] == 3
    fps = tmp_path / "r" / "logs" / "scalars" / "train" / "fps.csv"
    assert [int(row.split(",")[0]) for row in fps.read_text().splitlines()] == [256, 512, 768]  # both runs logged


def raylets() -> int:
    return len(subprocess.run(["pgrep", "-f", "raylet"], capture_output=True, text=True).stdout.split())


def test_sigterm_on_ray_ends_the_run_with_a_checkpoint_and_ray_shut_down(tmp_path):
    before = raylets()
    returncode, out, err = train_then_sigterm(
        [*SMOKE, f"runs_dir={tmp_path}", "exp_name=t", "collector.total_frames=100000000",
         "checkpoint.every_frames=100000000"], tmp_path / "t")
    assert returncode == 0 and "stopped by SIGTERM" in out, err
    frames = load(tmp_path / "t" / "checkpoints" / "last.pt")["counters"]["frames"]
    assert frames >= 256 and frames % 256 == 0
    deadline = time.time() + 30
    while raylets() > before and time.time() < deadline:  # the local instance's processes exit
        time.sleep(0.5)
    assert raylets() <= before


def test_stage_switch_and_new_weights_reach_every_ray_actor(local_ray):
    from tensordict import TensorDict

    from mrta.collectors import EnvFactory, make_collector, push_stage
    from mrta.collectors.ray import RayConfig
    from mrta.models import ObservationShapes, make_actor_critic

    one = {"robots": {"count": 1}, "goals": {"count": 1}, "episode": {"t_max": 1.0}}
    two = {"robots": {"count": 2}, "goals": {"count": 2}, "episode": {"t_max": 1.0}}
    factory = EnvFactory("single", {"episode": {"t_max": 1.0}}, num_envs=4, stage={"stage": one, "stage_id": 0})
    probe = factory()
    model = make_actor_critic(ObservationShapes.from_spec(probe.observation_spec), action_spec=probe.full_action_spec)
    collector = make_collector(factory, model, backend="ray", ray=RayConfig(num_collectors=2),
                               frames_per_batch=2 * 4 * 16)
    try:
        it = iter(collector)
        first = next(it)
        assert first.shape == (2, 4, 16) and (first["stage_id"] == 0).all()
        push_stage(collector, {"stage": two, "stage_id": 1})
        assert collector.get_distant_attr("env.base_env.stage") == [1, 1]  # read back from both actors
        batches = [next(it) for _ in range(2)]
        assert (batches[1]["stage_id"] == 1).all()  # every arena of both actors has reset into it
        assert (batches[1]["agents", "slot_active"].squeeze(-1).sum(-1) == 2).all()
        with torch.no_grad():
            for p in model.parameters():
                p.fill_(0.25)
        collector.update_policy_weights_(TensorDict.from_module(model).data)
        for remote in collector.get_distant_attr("policy"):
            assert all(bool((p == 0.25).all()) for p in remote.parameters())
    finally:
        collector.shutdown()


def test_a_killed_ray_actor_ends_the_run_with_a_message_and_its_state_saved(tmp_path, local_ray, monkeypatch, capsys):
    from mrta.train.trainer import Trainer

    push = Trainer.push_weights

    def push_then_kill_one(self):
        push(self)
        if self.counters.iterations == 0:
            ray.kill(self.collector.remote_collectors[0])

    monkeypatch.setattr(Trainer, "push_weights", push_then_kill_one)
    args = [*SMOKE, f"runs_dir={tmp_path}", "exp_name=k", "collector.total_frames=2560"]
    assert main(args) == 5
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith("mrta-train: stopped: a Ray collector actor died") and "resume=auto" in err[-1]
    assert load(tmp_path / "k" / "checkpoints" / "last.pt")["counters"]["frames"] == 256
    monkeypatch.setattr(Trainer, "push_weights", push)
    assert main([*args, "resume=auto", "collector.total_frames=512"]) == 0


cuda = pytest.mark.skipif(not torch.cuda.is_available(), reason="needs CUDA")


@cuda
@pytest.mark.parametrize("backend", ["local", "ray"])
def test_cuda_learner_trains_with_local_or_ray_collectors(tmp_path, backend):
    """device=cuda: the model, loss and GAE on the GPU; the simulator too in-process, Ray
    collectors on CPU with CPU copies of the weights."""
    args = [*SMOKE, f"collector.backend={backend}", "device=cuda", f"runs_dir={tmp_path}", "exp_name=g"]
    assert main(args) == 0
    assert load(tmp_path / "g" / "checkpoints" / "last.pt")["counters"]["frames"] == 512
