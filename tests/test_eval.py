"""Evaluation: metrics on hand-built episodes, baselines, reports, pictures, export, bad arguments."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from PIL import Image

from mrta.envs import make_env
from mrta.eval.baselines import make_baseline
from mrta.eval.cli import main as eval_main
from mrta.eval.metrics import (
    EpisodeLog,
    allocation_optimality,
    bootstrap_ci,
    makespan,
    path_efficiency,
    per_robot,
    summarize,
)
from mrta.eval.runner import run_episodes

ROOT = Path(__file__).resolve().parents[1]


def episode(*, success=True, claimed=(0, 1), arrival=(2.0, 3.0), collision_time=(np.nan, np.nan)):
    """Two robots driving straight right 1 m in 10 steps of 0.1 s; goals 1 m to the right of each."""
    T = 10
    x = np.linspace(0, 1, T + 1)
    positions = np.stack([np.stack([x, np.zeros_like(x)], -1), np.stack([x, np.ones_like(x)], -1)], axis=1)  # [T+1, 2, 2]
    commands = np.tile(np.array([[0.25, 0.0], [0.2, 0.5]]), (T, 1, 1))
    acting = np.ones((T, 2), dtype=bool)
    acting[5:, 1] = False  # robot 1 parked after 5 steps
    return EpisodeLog(
        success=success, collision=bool(np.isfinite(collision_time).any()), timeout=not success, duration=1.0,
        control_period=0.1, positions=positions, commands=commands, acting=acting,
        goals=np.array([[1.25, 0.0], [1.25, 1.0]]), claimed_goal=np.array(claimed), arrival_time=np.array(arrival),
        collision_time=np.array(collision_time), occupied_events=1, tolerance=0.25,
    )


def test_makespan_is_the_last_arrival_of_a_successful_episode():
    assert makespan(episode()) == 3.0
    assert np.isnan(makespan(episode(success=False)))


def test_allocation_optimality_against_hungarian():
    assert allocation_optimality(episode()) == pytest.approx(1.0)
    # swapped goals: each robot drove to the other's goal
    swapped = allocation_optimality(episode(claimed=(1, 0)))
    crossed = 2 * np.hypot(1.25, 1.0)
    assert swapped == pytest.approx(crossed / 2.5)
    assert np.isnan(allocation_optimality(episode(success=False, claimed=(0, -1))))


def test_path_efficiency_counts_the_tolerance():
    # 1.25 m to the goal, 0.25 m tolerance: 1 m needed, 1 m driven
    assert path_efficiency(episode()) == pytest.approx([1.0, 1.0])


def test_bootstrap_interval_brackets_the_mean():
    lo, hi = bootstrap_ci(np.array([1.0] * 70 + [0.0] * 30), seed=1)
    assert lo < 0.7 < hi and hi - lo < 0.25
    assert bootstrap_ci(np.ones(10)) == (1.0, 1.0)


def test_per_robot_table_columns():
    rows = per_robot([episode(collision_time=(0.5, np.nan)), episode()], wall_seconds=2.0)
    r0, r1 = rows
    assert r0["linear_velocity_mean"] == pytest.approx(0.25) and r0["linear_velocity_std"] == pytest.approx(0.0)
    assert r1["angular_velocity_mean"] == pytest.approx(0.5)
    assert r0["collisions"] == 1 and r0["collision_time_mean"] == 0.5 and r1["collisions"] == 0
    assert r0["goals_reached"] == 2 and r1["goal_time_mean"] == 3.0
    assert r0["commands"] == 20 and r1["commands"] == 10 and r0["control_hz"] == 10.0


def test_summary_rates_and_counts():
    s = summarize([episode(), episode(success=False, claimed=(0, -1), arrival=(2.0, np.nan))])
    assert s["success_rate"] == 0.5 and s["timeout_rate"] == 0.5 and s["goal_rate"] == 0.75
    assert s["makespan_mean"] == 3.0 and s["duplicate_goal_events"] == 2
    assert len(s["per_robot"]) == 2


@pytest.mark.parametrize("name", ["hungarian", "greedy", "random"])
def test_each_baseline_runs_episodes(name):
    env = make_env("full", num_envs=2, episode={"t_max": 3.0}, goals={"resample": "every_episode"})
    result = run_episodes(env, make_baseline(name, env.spec, seed=0), episodes=2, seed=0)
    assert len(result.episodes) == 2
    for ep in result.episodes:
        assert ep.positions.shape[1] == 4 and ep.commands.shape[0] == ep.positions.shape[0] - 1


def test_hungarian_reaches_every_goal_in_an_empty_arena():
    env = make_env("full", num_envs=4, static_obstacles={"circles": 0, "boxes": 0}, moving_obstacles={"count": 0},
                   goals={"resample": "every_episode"}, episode={"t_max": 60.0})
    result = run_episodes(env, make_baseline("hungarian", env.spec), episodes=8, seed=3)
    s = summarize(result.episodes)
    assert s["success_rate"] >= 0.75, s
    assert s["allocation_optimality"] == pytest.approx(1.0, abs=0.05)


def test_harness_spawns_each_episode_once_and_leaves_finished_arenas_be(monkeypatch):
    """An arena that has run all its episodes is not restarted (a spawn per episode, no more)
    while the others go on, and their episodes are those one arena alone runs."""
    from mrta.eval import runner

    def run(num_envs: int) -> tuple[list, list[int]]:
        env = make_env("single", num_envs=num_envs, episode={"t_max": 20.0}, goals={"resample": "every_episode"})
        seeds = []
        reset = runner._reset_arena
        monkeypatch.setattr(runner, "_reset_arena", lambda env, td, arena, seed: (seeds.append(seed),
                                                                                  reset(env, td, arena, seed))[1])
        return run_episodes(env, make_baseline("hungarian", env.spec), episodes=8, seed=3).episodes, seeds

    together, seeds = run(4)
    durations = [ep.duration for ep in together]
    assert len(seeds) == 8 and len(set(durations)) > 1  # arenas finish at different steps
    alone, _ = run(1)
    assert [(ep.success, ep.duration) for ep in together] == [(ep.success, ep.duration) for ep in alone]


def test_hungarian_assigns_distinct_goals():
    env = make_env("full", num_envs=3, static_obstacles={"circles": 0, "boxes": 0}, moving_obstacles={"count": 0})
    td = env.reset()
    target = make_baseline("hungarian", env.spec).targets(td)
    for b in range(3):
        assert sorted(target[b].tolist()) == [0, 1, 2, 3]


def test_render_returns_an_rgb_array():
    env = make_env("full", num_envs=2)
    env.reset()
    img = env.render(1, size=120, lidar=True)
    assert img.shape == (120, 120, 3) and img.dtype == np.uint8
    assert len(np.unique(img.reshape(-1, 3), axis=0)) > 5  # walls, obstacles, robots, goals


def test_eval_cli_writes_report_plots_and_gif(tmp_path, capsys):
    out = tmp_path / "ev"
    args = ["policy=hungarian", "scenario=single", "episodes=2", "num_envs=2", "compile=false",
            "plot_episodes=1", "gif_episodes=1", f"out={out}", "seed=5"]
    assert eval_main(args) == 0
    assert "| success_rate |" in capsys.readouterr().out
    report = json.loads((out / "report.json").read_text())
    for key in ["episodes", "success_rate", "success_rate_ci95", "collision_rate", "timeout_rate", "makespan_mean",
                "makespan_std", "allocation_optimality", "duplicate_goal_events", "path_efficiency",
                "inference_ms_per_action", "host_cpu_steal", "per_robot"]:
        assert key in report, key
    assert report["host_cpu_steal"] is None or 0.0 <= report["host_cpu_steal"] <= 1.0
    for key in ["control_hz", "linear_velocity_mean", "linear_velocity_std", "angular_velocity_mean",
                "angular_velocity_std", "collisions", "collision_time_mean", "collision_time_std", "goals_reached",
                "goal_time_mean", "goal_time_std"]:
        assert key in report["per_robot"][0], key
    assert (out / "report.md").read_text().startswith("# Evaluation")
    assert Image.open(out / "trajectory_0.png").size[0] > 100
    gif = Image.open(out / "episode.gif")
    (steps,) = report["gif_episode_steps"]
    assert gif.n_frames == steps + 1 > 2  # the start and every step of arena 0's first episode
    # the same arguments again: the report is not overwritten
    before = (out / "report.json").read_text()
    assert eval_main(args) == 2
    assert (out / "report.json").read_text() == before


def test_eval_on_pymunk_reports_the_sim_to_sim_gap(tmp_path, capsys):
    out = tmp_path / "pm"
    args = ["policy=hungarian", "scenario=single", "episodes=2", "num_envs=2", "compile=false", "backend=pymunk",
            "sim_to_sim=true", "plot_episodes=0", "gif_episodes=0", f"out={out}", "seed=3", "progress_bar=false"]
    assert eval_main(args) == 0
    assert "success gap torch - pymunk" in capsys.readouterr().out
    report = json.loads((out / "report.json").read_text())
    gap = report["sim_to_sim"]
    assert gap["pymunk"]["success_rate"] == report["success_rate"]  # the main run is the pymunk one
    assert gap["success_gap"] == pytest.approx(gap["torch"]["success_rate"] - gap["pymunk"]["success_rate"])
    assert Image.open(out / "pymunk_space.png").size[0] > 100


@pytest.mark.parametrize(
    "args, message",
    [
        (["policy=checkpoint"], "needs checkpoint=PATH"),
        (["policy=checkpoint", "checkpoint=/nonexistent.pt"], "no such file"),
        (["policy=astar"], "policy must be one of"),
        (["policy=random", "episodes=0"], "episodes must be >= 1"),
        (["policy=random", "episodes=10", "num_envs=3"], "num_envs must be 0 or divide"),
        (["policy=random", "bogus=1"], "unknown key 'bogus'"),
        (["policy=random", "backend=bullet"], "backend must be one of"),
        (["policy=random", "stage=two_robots"], "needs curriculum=NAME"),
        (["policy=random", "curriculum=default", "stage=nope"], "has stages"),
        (["policy=random", "overrides.robots.stop_distance=0"], "robots.stop_distance must be null or > 0"),
        (["policy=random", "overrides.robots.bogus=1"], "unknown key"),
        (["policy=random", "seed=-1"], "seed must be an integer in [0, 2**63), got -1"),
    ],
)
def test_bad_eval_arguments_exit_non_zero_and_write_nothing(tmp_path, capsys, args, message):
    out = tmp_path / "never"
    assert eval_main([*args, f"out={out}"]) == 2
    assert message in capsys.readouterr().err
    assert not out.exists()


def test_a_bad_value_in_the_scenario_file_is_named_though_the_protocol_replaces_it(tmp_path, capsys):
    scenario = tmp_path / "mine.yaml"
    scenario.write_text("goals:\n  resample: sometimes\n")
    assert eval_main(["policy=random", f"scenario={scenario}", "episodes=2", "num_envs=2", f"out={tmp_path / 'ev'}"]) == 2
    assert "goals.resample" in capsys.readouterr().err and not (tmp_path / "ev").exists()


def test_eval_writes_only_into_a_new_or_empty_directory(tmp_path, capsys):
    args = ["policy=random", "scenario=single", "episodes=2", "num_envs=2", "compile=false", "plot_episodes=0",
            "gif_episodes=0", "progress_bar=false"]
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "report.md").write_text("my notes")  # no report.json: still a user's file
    assert eval_main([*args, f"out={mine}"]) == 2
    assert "not an empty directory" in capsys.readouterr().err and (mine / "report.md").read_text() == "my notes"
    (tmp_path / "file").write_text("x")
    assert eval_main([*args, f"out={tmp_path / 'file' / 'ev'}"]) == 2
    assert "is a file, not a directory" in capsys.readouterr().err
    (tmp_path / "empty").mkdir()
    assert eval_main([*args, f"out={tmp_path / 'empty'}"]) == 0


def test_eval_overrides_change_the_scenario_and_are_reported(tmp_path):
    out = tmp_path / "monitored"
    args = ["policy=random", "overrides.robots.stop_distance=0.01", "episodes=2", "num_envs=2", "compile=false",
            "plot_episodes=0", "gif_episodes=0", f"out={out}", "progress_bar=false"]
    assert eval_main(args) == 0
    assert json.loads((out / "report.json").read_text())["config"]["overrides"] == {"robots": {"stop_distance": 0.01}}
    assert 'overrides={"robots": {"stop_distance": 0.01}}' in (out / "report.md").read_text().splitlines()[0]


# -- export ------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory):
    from mrta.train.cli import main as train_main

    root = tmp_path_factory.mktemp("export")
    assert train_main(["preset=smoke", f"runs_dir={root}", "exp_name=x", "collector.total_frames=256"]) == 0
    return root / "x" / "checkpoints" / "last.pt"


@pytest.mark.parametrize("fmt", ["torchscript", "onnx"])
def test_exported_actor_matches_the_torch_module(checkpoint, tmp_path, fmt):
    from mrta.eval.export import INPUT_NAMES, example_inputs, robot_actor
    from mrta.eval.export import main as export_main
    from mrta.train.evaluate import load_model

    out = tmp_path / f"actor.{fmt}"
    assert export_main([f"checkpoint={checkpoint}", f"format={fmt}", f"out={out}"]) == 0
    actor = robot_actor(load_model(checkpoint)[0])
    for seed in range(3):
        torch.manual_seed(seed)
        x = example_inputs(actor.encoder.shapes, (1,))
        x = (torch.randn_like(x[0]), torch.randn_like(x[1]), *x[2:])
        with torch.no_grad():
            want = [t.numpy() for t in actor(*x)]
        if fmt == "torchscript":
            got = [t.numpy() for t in torch.jit.load(str(out))(*x)]
        else:
            import onnxruntime as ort

            got = ort.InferenceSession(str(out)).run(None, {n: v.numpy() for n, v in zip(INPUT_NAMES, x, strict=True)})
        assert [g.tolist() for g in got] == [w.tolist() for w in want]
    assert export_main([f"checkpoint={checkpoint}", f"format={fmt}", f"out={out}"]) == 2  # exists: not overwritten


@pytest.mark.parametrize("option", ["set", "movers"])
def test_model_options_train_export_and_agree_with_onnx(tmp_path, option):
    """``model.goals=set`` (the set encoder) and ``observation.movers`` (two more inputs)."""
    import onnxruntime as ort

    from mrta.eval.export import example_inputs, robot_actor
    from mrta.eval.export import main as export_main
    from mrta.models.policy import encoder_of
    from mrta.train.cli import main as train_main
    from mrta.train.evaluate import load_model

    overrides = {"set": ["model.goals=set"], "movers": ["env.scenario=full", "env.overrides.observation.movers=2"]}
    assert train_main(["preset=smoke", f"runs_dir={tmp_path}", "exp_name=opt", *overrides[option],
                       "collector.total_frames=256"]) == 0
    ckpt, out = tmp_path / "opt" / "checkpoints" / "last.pt", tmp_path / "opt.onnx"
    model, cfg, _ = load_model(ckpt)
    encoder = encoder_of(model)
    if option == "set":
        assert cfg.model.goals == "set" and hasattr(encoder, "goal_tokens")
    else:
        assert encoder.shapes.movers == 2 and encoder.input_names[-2:] == ["movers", "mover_mask"]
    assert export_main([f"checkpoint={ckpt}", "format=onnx", f"out={out}"]) == 0
    actor = robot_actor(model)
    session = ort.InferenceSession(str(out))
    assert [i.name for i in session.get_inputs()] == actor.input_names
    for seed in range(3):
        torch.manual_seed(seed)
        x = example_inputs(actor.encoder.shapes, (1,))
        x = tuple(torch.randn_like(v) if v.is_floating_point() and i != 2 else v for i, v in enumerate(x))
        with torch.no_grad():
            want = [t.numpy() for t in actor(*x)]
        got = session.run(None, {n: v.numpy() for n, v in zip(actor.input_names, x, strict=True)})
        assert [g.tolist() for g in got] == [w.tolist() for w in want]


def test_exported_actor_agrees_with_the_deterministic_policy(checkpoint):
    from torchrl.envs.utils import ExplorationType, set_exploration_type

    from mrta.eval.export import robot_actor
    from mrta.train.evaluate import load_model, load_policy

    policy, cfg, _ = load_policy(checkpoint)
    actor = robot_actor(load_model(checkpoint)[0])
    env = make_env(cfg.env.scenario, num_envs=3, **cfg.env.overrides)
    td = env.reset()
    with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
        td = policy(td)
        obs = td["agents", "observation"]
        lin, ang = actor(*(obs.get(n, torch.zeros(obs["goal_mask"].shape)) for n in actor.input_names))
    assert torch.equal(lin, td["agents", "action", "linear"]) and torch.equal(ang, td["agents", "action", "angular"])


def test_plot_script_draws_the_training_curves(checkpoint, tmp_path):
    import subprocess
    import sys
    from pathlib import Path

    run = checkpoint.parent.parent
    out = tmp_path / "plots"
    root = Path(__file__).resolve().parents[1]
    done = subprocess.run([sys.executable, str(root / "scripts" / "plot.py"), f"run={run}", f"out={out}"],
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    for name in ("episode_reward.png", "success_rate.png", "reward_terms.png"):
        assert Image.open(out / name).size[0] > 100
    bad = subprocess.run([sys.executable, str(root / "scripts" / "plot.py"), f"run={tmp_path / 'none'}"],
                         capture_output=True, text=True, timeout=120)
    assert bad.returncode == 2 and "does not exist" in bad.stderr


def test_shipped_checkpoint_runs_on_the_full_task(tmp_path):
    """pretrained/mrta_full_task.pt (the model card) loads with weights_only and evaluates."""
    from pathlib import Path

    ckpt = Path(__file__).parents[1] / "pretrained" / "mrta_full_task.pt"
    out = tmp_path / "shipped"
    args = [f"checkpoint={ckpt}", "episodes=2", "num_envs=2", "compile=false", "plot_episodes=0", "gif_episodes=0",
            f"out={out}", "progress_bar=false"]
    assert eval_main(args) == 0
    report = json.loads((out / "report.json").read_text())
    assert report["episodes"] == 2 and report["goal_rate"] >= 0.75
    # by default under the checkpoint's env.deploy: the four layers, the shield on scan tracks
    assert report["layers"] == {"stall_recovery": 1.5, "held_goal_margin": 0.01, "mover_shield": 1.0,
                                "mover_shield_tracks": "scan", "stop_distance": 0.005}
    assert "layers={" in (out / "report.md").read_text()
    alone = tmp_path / "alone"
    assert eval_main([*args[:-2], f"out={alone}", "progress_bar=false", "deploy=false"]) == 0
    report = json.loads((alone / "report.json").read_text())
    assert report["layers"] == {} and report["reverse_fraction"] in (0.0, None)  # forward-only bins
    assert "layers=none" in (alone / "report.md").read_text()


def test_deploy_overrides_are_the_exported_scenario_and_not_trainings(tmp_path):
    """env.deploy reaches the ONNX actor's scenario (so PolicyRunner runs the layers by default),
    never the training scenario; the paper preset deploys its policy alone."""
    from mrta.deploy import PolicyRunner
    from mrta.envs import load_scenario
    from mrta.eval.export import export
    from mrta.train.config import deploy_overrides, env_overrides, load_train_config

    cfg = load_train_config(["preset=smoke", f"runs_dir={tmp_path}", "env.deploy.robots.mover_shield=0.7",
                             "env.overrides.robots.stop_distance=0.02"])
    trained = load_scenario(cfg.env.scenario, **env_overrides(cfg)).robots  # what the trainer builds
    deployed = load_scenario(cfg.env.scenario, **deploy_overrides(cfg)).robots
    assert (trained.mover_shield, trained.stall_recovery, trained.stop_distance) == (None, None, 0.02)
    assert (deployed.mover_shield, deployed.stall_recovery, deployed.mover_shield_tracks) == (0.7, 1.5, "scan")
    assert deployed.stop_distance == 0.02  # a layer the policy trained under stays as it learned
    assert load_train_config(["preset=paper"]).env.deploy == {}
    cleared = load_train_config(["preset=smoke", "env.deploy={}"])
    assert cleared.env.deploy == {} and cleared.env.overrides == load_train_config(["preset=smoke"]).env.overrides
    ckpt = Path(__file__).parents[1] / "pretrained" / "mrta_full_task.pt"
    runner = PolicyRunner(export(ckpt, "onnx", tmp_path / "actor.onnx"))
    r = runner.spec["robots"]
    assert (r["mover_shield"], r["mover_shield_tracks"], r["stop_distance"]) == (1.0, "scan", 0.005)
    assert runner.mover_shield == 1.0 and runner.reads_tracks is False  # its own scan tracks: no movers= needed


def test_shipped_onnx_actor_answers_with_two_bins():
    from pathlib import Path

    import onnxruntime as ort

    path = Path(__file__).parents[1] / "pretrained" / "mrta_full_task_actor.onnx"
    sess = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    feeds = {}
    for inp in sess.get_inputs():
        dtype = np.bool_ if "mask" in inp.name else np.float32
        feeds[inp.name] = np.ones([d if isinstance(d, int) else 1 for d in inp.shape], dtype=dtype)
    lin, ang = sess.run(None, feeds)
    assert 0 <= int(lin.ravel()[0]) < 17 and 0 <= int(ang.ravel()[0]) < 17


def test_paired_comparison_matches_episodes_and_reports_the_makespan_ratio(tmp_path, capsys):
    from mrta.eval.compare import main as compare_main
    from mrta.eval.compare import paired

    def rec(i, success, span):
        return {"index": i, "layout_seed": 100 + i, "success": success, "makespan": span if success else None}

    a = [rec(0, True, 10.0), rec(1, True, 20.0), rec(2, False, None), rec(3, True, 30.0)]
    b = [rec(0, True, 5.0), rec(1, False, None), rec(2, True, 8.0), rec(3, True, 15.0)]
    out = paired(a, b)
    assert out["success_a"] == 0.75 and out["success_b"] == 0.75 and out["success_diff"] == 0.0
    assert out["both_succeeded"] == 2 and out["makespan_ratio"] == pytest.approx(40.0 / 20.0)
    lo, hi = out["makespan_ratio_ci95"]
    assert lo == pytest.approx(2.0) and hi == pytest.approx(2.0)  # every paired episode has ratio 2
    for name, records in (("a", a), ("b", b[:3])):
        (tmp_path / name).mkdir()
        (tmp_path / name / "episodes.jsonl").write_text("".join(json.dumps(r) + "\n" for r in records))
    assert compare_main([f"a={tmp_path / 'a'}", f"b={tmp_path / 'b'}"]) == 2  # episode 3 only in a
    assert "different episodes" in capsys.readouterr().err
    assert compare_main([f"a={tmp_path / 'a'}", f"b={tmp_path / 'missing'}"]) == 2
    capsys.readouterr()
    for name in ("a", "b"):  # two evaluation directories of different scenarios do not pair
        (tmp_path / name / "report.json").write_text(json.dumps({"config": {"scenario": f"{name}.yaml", "protocol": "independent"}}))
    assert compare_main([f"a={tmp_path / 'a'}", f"b={tmp_path / 'b'}"]) == 2
    assert "different tasks (scenario: 'a' in a, 'b' in b)" in capsys.readouterr().err
    (tmp_path / "b" / "report.json").unlink()
    for name, text, message in (("c", '{"index": "x"}\n', "no 'layout_seed'"), ("d", "[1, 2]\n", "no 'index'"),
                                ("e", "", "no episode records")):
        (tmp_path / name).mkdir()
        (tmp_path / name / "episodes.jsonl").write_text(text)
        assert compare_main([f"a={tmp_path / 'a'}", f"b={tmp_path / name}"]) == 2
        assert message in capsys.readouterr().err
    (tmp_path / "f" / "episodes.jsonl").mkdir(parents=True)  # a directory where the records belong
    assert compare_main([f"a={tmp_path / 'a'}", f"b={tmp_path / 'f'}"]) == 2
    assert "is a directory, not the episode records" in capsys.readouterr().err
    for args, message in ((["a=x"], "missing key 'b'"), (["a=x", "b=y", "c=z"], "unknown key 'c'")):
        assert compare_main(args) == 2
        err = capsys.readouterr().err
        assert message in err and len(err.strip().splitlines()) == 1


def test_compare_ends_quietly_when_its_reader_closes_stdout(tmp_path):
    """``compare.py ... | head``: the reader gone before the JSON is written gives exit 141, no traceback."""
    records = [{"index": i, "layout_seed": i, "success": True, "makespan": 10.0 + i} for i in range(3)]
    for name in ("a", "b"):
        (tmp_path / name).mkdir()
        (tmp_path / name / "episodes.jsonl").write_text("".join(json.dumps(r) + "\n" for r in records))
    import os

    read_end, write_end = os.pipe()
    os.close(read_end)  # every write to the pipe now fails with EPIPE
    script = Path(__file__).resolve().parents[1] / "scripts" / "compare.py"
    try:
        res = subprocess.run([sys.executable, str(script), f"a={tmp_path / 'a'}", f"b={tmp_path / 'b'}"],
                             stdout=write_end, stderr=subprocess.PIPE, text=True, timeout=120)
    finally:
        os.close(write_end)
    assert res.returncode == 141 and "Traceback" not in res.stderr, res.stderr


def test_eval_ends_quietly_when_its_reader_closes_stdout_and_keeps_its_report(tmp_path):
    """``eval.py ... | head``: the tables print after the files are written, so a closed pipe
    gives exit 141 without a traceback and the report is whole."""
    import os

    read_end, write_end = os.pipe()
    os.close(read_end)
    script = Path(__file__).resolve().parents[1] / "scripts" / "eval.py"
    try:
        res = subprocess.run([sys.executable, str(script), "policy=random", "episodes=2", "num_envs=2", "plot_episodes=0",
                              "gif_episodes=0", "progress_bar=false", f"out={tmp_path / 'r'}"],
                             stdout=write_end, stderr=subprocess.PIPE, text=True, timeout=300)
    finally:
        os.close(write_end)
    assert res.returncode == 141 and "Traceback" not in res.stderr, res.stderr
    assert json.loads((tmp_path / "r" / "report.json").read_text())["episodes"] == 2


def test_paired_comparison_splits_the_makespan_by_allocation():
    """Same robot on every goal in both runs or not: the makespan ratio of each group, and each
    run's mean time of its first, second, ... claim."""
    from mrta.eval.compare import paired

    def rec(i, goals, arrivals):
        return {"index": i, "layout_seed": i, "success": True, "makespan": max(arrivals), "claimed_goal": goals,
                "arrival_time": arrivals}

    a = [rec(0, [0, 1], [2.0, 4.0]), rec(1, [1, 0], [1.0, 9.0]), rec(2, [0, 1], [3.0, 6.0])]
    b = [rec(0, [0, 1], [2.0, 4.0]), rec(1, [0, 1], [3.0, 3.0]), rec(2, [0, 1], [3.0, 3.0])]
    out = paired(a, b)
    assert out["same_allocation"] == 2  # episodes 0 and 2
    assert out["makespan_ratio_same_allocation"] == pytest.approx((4.0 + 6.0) / (4.0 + 3.0))
    assert out["makespan_ratio_other_allocation"] == pytest.approx(9.0 / 3.0)
    assert out["claim_times_a"] == pytest.approx([2.0, 19.0 / 3.0]) and out["claim_times_b"] == pytest.approx([8 / 3, 10 / 3])
    older = [{k: v for k, v in r.items() if k != "claimed_goal"} for r in a]  # records without the claims
    assert "same_allocation" not in paired(older, b)


def test_timeout_kinds_collision_breakdown_and_driving_direction():
    from mrta.eval.metrics import collision_breakdown, driving_direction, timeout_kind

    T = 200  # 20 s
    x = np.linspace(0, 1, T + 1)
    moving = np.stack([np.stack([x, np.zeros_like(x)], -1)], axis=1)  # [T+1, 1, 2]: 1 m in 20 s
    still = np.zeros_like(moving)
    still[:100] = moving[:100]  # then stands for the last 10 s
    cmd = np.zeros((T, 1, 2))
    cmd[:120, 0, 0] = 0.1
    cmd[120:150, 0, 0] = -0.05  # 30 of 150 moving steps backwards
    base = dict(success=False, collision=False, timeout=True, duration=20.0, control_period=0.1, commands=cmd,
                acting=np.ones((T, 1), dtype=bool), goals=np.array([[4.0, 4.0]]), claimed_goal=np.array([-1]),
                arrival_time=np.array([np.nan]), collision_time=np.array([np.nan]))
    assert timeout_kind(EpisodeLog(positions=moving, **base)) == "still_driving"
    assert timeout_kind(EpisodeLog(positions=still, **base)) == "stalled"
    assert timeout_kind(EpisodeLog(positions=moving, **{**base, "timeout": False})) is None
    v, reverse = driving_direction([EpisodeLog(positions=moving, **base)])
    assert reverse == pytest.approx(30 / 150) and v == pytest.approx((120 * 0.1 - 30 * 0.05) / 150)
    hit = EpisodeLog(positions=moving, collision_cause=np.array([2]), collision_struck=np.array([True]), **base)
    rammed = EpisodeLog(positions=moving, collision_cause=np.array([3]), collision_struck=np.array([False]), **base)
    out = collision_breakdown([hit, rammed, EpisodeLog(positions=moving, **base)])
    assert out["moving_obstacle"] == {"driving_into": 0, "struck": 1}
    assert out["static_obstacle"] == {"driving_into": 1, "struck": 0}
    assert out["robot"] == out["wall"] == {"driving_into": 0, "struck": 0}


def test_mover_strikes_are_counted_by_where_the_mover_was_seen_from_the_robot():
    from mrta.eval.metrics import mover_strike_bearings

    T = 10  # the collision at step 5 (0.5 s); the robot at (1, 1) heading +y
    pos = np.ones((T + 1, 1, 2))
    base = dict(success=False, collision=True, timeout=False, duration=1.0, control_period=0.1, positions=pos,
                commands=np.zeros((T, 1, 2)), acting=np.ones((T, 1), dtype=bool), goals=np.array([[4.0, 4.0]]),
                claimed_goal=np.array([-1]), arrival_time=np.array([np.nan]), collision_time=np.array([0.5]),
                collision_struck=np.array([True]), headings=np.full((T + 1, 1), np.pi / 2))

    def struck_from(dx, dy, cause=2):
        movers = np.full((T + 1, 2, 2), 4.0)  # the second mover far away
        movers[5, 0] = (1 + dx, 1 + dy)
        return EpisodeLog(collision_cause=np.array([cause]), mover_positions=movers, **base)

    eps = [struck_from(0.1, 0.39), struck_from(-0.4, 0.05), struck_from(0.4, -0.1), struck_from(0.1, -0.4),
           struck_from(0.0, 0.4, cause=3), EpisodeLog(collision_cause=np.array([2]), **base)]
    assert mover_strike_bearings(eps) == {"front": 1, "side": 2, "back": 1}


def test_demo_writes_the_report_and_pictures_and_replaces_its_own_output(tmp_path):
    out = tmp_path / "demo"
    cmd = [sys.executable, str(ROOT / "scripts" / "demo.py"), f"out={out}", "episodes=2"]
    for run in range(2):
        res = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
        assert res.returncode == 0, res.stderr
        assert {"report.md", "report.json", "episodes.jsonl", "trajectory_0.png", "episode.gif"} <= {p.name for p in out.iterdir()}
        assert "| success_rate |" in res.stdout and f"files in {out}/" in res.stdout
        assert ("replacing the previous demo output" in res.stdout) == (run == 1)
    assert json.loads((out / "report.json").read_text())["episodes"] == 2
    other = tmp_path / "mine"
    other.mkdir()
    (other / "notes.txt").write_text("keep")
    res = subprocess.run([*cmd[:2], f"out={other}", "episodes=2"], capture_output=True, text=True, timeout=120)
    assert res.returncode == 2 and "not written by a demo" in res.stderr and (other / "notes.txt").read_text() == "keep"
    aside = tmp_path / "demo.previous"  # where a demo keeps the last output while it runs: a user's folder stays
    aside.mkdir()
    (aside / "thesis.txt").write_text("keep")
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert res.returncode == 2 and "not written by a demo" in res.stderr and (aside / "thesis.txt").read_text() == "keep"
    assert (out / "report.json").is_file()


def test_quick_evaluation_is_the_harness_on_the_same_episodes(tmp_path, capsys):
    """``python -m mrta.train.evaluate`` and ``scripts/eval.py`` share the episode loop: the same
    checkpoint and seed give the same outcomes."""
    from mrta.train.evaluate import main as quick_main

    ckpt = ROOT / "pretrained" / "mrta_full_task.pt"
    assert quick_main([f"checkpoint={ckpt}", "episodes=4", "num_envs=2", "seed=8"]) == 0
    quick = json.loads(capsys.readouterr().out)
    out = tmp_path / "full"
    assert eval_main([f"checkpoint={ckpt}", "episodes=4", "num_envs=2", "seed=8", "compile=false", "plot_episodes=0",
                      "gif_episodes=0", f"out={out}", "progress_bar=false"]) == 0
    report = json.loads((out / "report.json").read_text())
    for key in ("success_rate", "collision_rate", "timeout_rate", "makespan_mean"):
        assert quick[key] == report[key], key


@pytest.mark.parametrize("args, message", [
    (["episodes=many"], "episodes"),
    (["episodes=4"], "checkpoint=PATH is required"),
    (["checkpoint=pretrained/mrta_full_task.pt", "episodes=5", "num_envs=2"], "multiple of num_envs"),
    (["checkpoint=pretrained/mrta_full_task.pt", "epsiodes=5"], "unknown key 'epsiodes'"),
    (["checkpoint=pretrained/mrta_full_task.pt", "seed=-3"], "seed must be an integer in [0, 2**63), got -3"),
])
def test_quick_evaluation_bad_arguments_are_one_line(capsys, args, message):
    from mrta.train.evaluate import main as quick_main

    assert quick_main(args) == 2
    err = capsys.readouterr().err
    assert message in err and len(err.strip().splitlines()) == 1
