"""Reliability as a user meets it: malformed files, two runs on one directory, a disk that
refuses writes, an interrupted evaluation, fuzzed scenario and curriculum dictionaries."""

import errno
import os
import pickle
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from mrta.config import ConfigError
from mrta.curriculum import load_curriculum
from mrta.envs import MultiRobotEnv, ScenarioError, load_scenario
from mrta.eval.cli import main as eval_main
from mrta.eval.export import main as export_main
from mrta.train.checkpoint import CheckpointManager, RunLock, load
from mrta.train.cli import main as train_main

ROOT = Path(__file__).resolve().parents[1]
SHIPPED = ROOT / "pretrained" / "mrta_full_task.pt"


def one_line_error(capsys, code: int, expected: int = 2) -> str:
    err = capsys.readouterr().err.strip()
    assert code == expected, err
    assert len(err.splitlines()) == 1 and "Traceback" not in err, err
    return err


# -- malformed YAML -----------------------------------------------------------------------------
BAD_YAML = {
    "syntax": ("robots:\n  count: [1, 2\n", r"YAML syntax error at line \d+, column \d+"),
    "list": ("- a\n- b\n", "expected a mapping of keys, got a list"),
    "scalar": ("42\n", "expected a mapping of keys, got a int"),
    "empty": ("", "the file is empty"),
}


@pytest.mark.parametrize("kind", sorted(BAD_YAML))
@pytest.mark.parametrize("key, what", [("preset", "preset"), ("env.scenario", "scenario"), ("curriculum", "curriculum")])
def test_malformed_yaml_is_one_line_naming_the_file(tmp_path, capsys, kind, key, what):
    text, match = BAD_YAML[kind]
    bad = tmp_path / "bad.yaml"
    bad.write_text(text)
    runs = tmp_path / "runs"
    args = ["preset=smoke", f"runs_dir={runs}", "exp_name=x", f"{key}={bad}"]
    if key == "preset":
        args = args[1:]
    err = one_line_error(capsys, train_main(args))
    assert what in err and str(bad) in err
    assert re.search(match, err), err
    assert not runs.exists()  # nothing created


@pytest.mark.parametrize("key", ["preset", "env.scenario", "curriculum"])
def test_a_directory_or_missing_yaml_is_one_line(tmp_path, capsys, key):
    folder = tmp_path / "dir.yaml"
    folder.mkdir()
    for value, match in ((folder, "is a directory"), (tmp_path / "none.yaml", "no file")):
        args = ["preset=smoke", f"runs_dir={tmp_path / 'runs'}", "exp_name=x", f"{key}={value}"]
        err = one_line_error(capsys, train_main(args[1:] if key == "preset" else args))
        assert match in err, err
    assert not (tmp_path / "runs").exists()


def test_yaml_syntax_error_names_line_and_column(tmp_path):
    bad = tmp_path / "s.yaml"
    bad.write_text("arena:\n  size: 5.0\nrobots:\n  count: [1, 2\n")
    with pytest.raises(ScenarioError, match=r"scenario .*s.yaml: YAML syntax error at line 5, column 1"):
        load_scenario(bad)


# -- malformed checkpoints ----------------------------------------------------------------------
class _Boom:
    """A pickle that would create a file when loaded."""

    def __init__(self, marker: str) -> None:
        self.marker = marker

    def __reduce__(self):
        return (os.system, (f"touch {self.marker}",))


def bad_checkpoints(tmp_path: Path) -> dict[str, tuple[Path, str]]:
    good = SHIPPED.read_bytes()
    (tmp_path / "truncated.pt").write_bytes(good[: len(good) // 2])
    (tmp_path / "random.pt").write_bytes(np.random.default_rng(0).integers(0, 256, 4096, dtype=np.uint8).tobytes())
    marker = tmp_path / "pwned"
    for protocol in (2, 4):
        with open(tmp_path / f"code{protocol}.pt", "wb") as f:
            pickle.dump({"model": _Boom(str(marker))}, f, protocol=protocol)
    torch.save({"weights": torch.zeros(3)}, tmp_path / "foreign.pt")
    state = load(SHIPPED)
    state["config"]["model"]["preset"] = "paper"  # these weights are the default network's
    torch.save(state, tmp_path / "other_size.pt")
    (tmp_path / "folder.pt").mkdir()
    return {
        "truncated": (tmp_path / "truncated.pt", "unreadable, truncated or not a torch checkpoint"),
        "random": (tmp_path / "random.pt", "not a torch checkpoint (the weights-only unpickler"),
        "code": (tmp_path / "code2.pt", "refused: it holds Python objects"),
        "code_protocol4": (tmp_path / "code4.pt", "not a torch checkpoint"),
        "foreign": (tmp_path / "foreign.pt", "not an mrta training checkpoint (no 'model' entry)"),
        "other_size": (tmp_path / "other_size.pt", "its network does not match"),
        "folder": (tmp_path / "folder.pt", "is a directory"),
        "missing": (tmp_path / "missing.pt", "no such file"),
    }


@pytest.mark.parametrize("command", ["eval", "export", "resume"])
def test_bad_checkpoints_are_refused_with_one_line_and_nothing_runs(tmp_path, capsys, command):
    for name, (path, match) in bad_checkpoints(tmp_path).items():
        out = tmp_path / f"out-{command}-{name}"
        if command == "eval":
            code = eval_main([f"checkpoint={path}", "episodes=2", "num_envs=2", f"out={out}", "progress_bar=false"])
        elif command == "export":
            code = export_main([f"checkpoint={path}", "format=onnx", f"out={out}.onnx"])
        else:
            # the network this run builds (paper) is not the checkpoint's (default)
            code = train_main(["preset=smoke", f"runs_dir={out}", "exp_name=r", f"resume={path}", "model.preset=paper"])
        err = one_line_error(capsys, code)
        assert match in err or (name == "missing" and "no such" in err), (name, err)
        assert not (out / "report.json").exists() and not Path(f"{out}.onnx").exists()
        if command == "resume":  # refused before the run directory exists, or removed with the failed trainer
            assert not (out / "r").exists(), name
    assert not (tmp_path / "pwned").exists()  # the pickle's code never ran


# -- malformed ONNX and bags ----------------------------------------------------------------------
def test_bad_policy_files_and_bags_are_one_line(tmp_path):
    import onnx
    from onnx import TensorProto, helper

    other = helper.make_model(helper.make_graph(
        [helper.make_node("Identity", ["x"], ["y"])], "g",
        [helper.make_tensor_value_info("x", TensorProto.FLOAT, [1])], [helper.make_tensor_value_info("y", TensorProto.FLOAT, [1])]),
        opset_imports=[helper.make_opsetid("", 17)])  # a released opset: onnx's default may be ahead of onnxruntime
    onnx.save(other, tmp_path / "other.onnx")
    (tmp_path / "random.onnx").write_bytes(os.urandom(2048))
    (tmp_path / "dir.onnx").mkdir()
    (tmp_path / "junk.bag").write_bytes(os.urandom(2048))
    (tmp_path / "junkdir").mkdir()
    actor = ROOT / "pretrained" / "mrta_full_task_actor.onnx"
    cases = [
        ([f"policy={tmp_path / 'other.onnx'}", f"bag={tmp_path / 'junkdir'}"], "not an mrta actor"),
        ([f"policy={tmp_path / 'random.onnx'}", f"bag={tmp_path / 'junkdir'}"], "not an ONNX model onnxruntime can load"),
        ([f"policy={tmp_path / 'dir.onnx'}", f"bag={tmp_path / 'junkdir'}"], "is a directory"),
        ([f"policy={actor}", f"bag={tmp_path / 'junk.bag'}"], "not a readable ROS 1 or ROS 2 bag"),
        ([f"policy={actor}", f"bag={tmp_path / 'junkdir'}"], "not a readable ROS 1 or ROS 2 bag"),
    ]
    for i, (args, match) in enumerate(cases):
        out = tmp_path / (f"o{i}.bag" if args[1].endswith(".bag") else f"o{i}")
        res = subprocess.run([sys.executable, str(ROOT / "scripts" / "replay_bag.py"), *args, f"out={out}"],
                             capture_output=True, text=True, timeout=120)
        err = res.stderr.strip()
        assert res.returncode == 2 and match in err and len(err.splitlines()) == 1, (args, err)
        assert not out.exists()


@pytest.mark.parametrize(("missing", "command", "extra"), [("onnxscript", "export", "export"), ("onnx", "export", "export"),
                                                        ("rosbags", "replay", "deploy"), ("onnxruntime", "replay", "deploy")])
def test_a_missing_optional_dependency_names_its_extra(tmp_path, capsys, monkeypatch, missing, command, extra):
    from mrta.deploy.bags import main as replay_main

    monkeypatch.setitem(sys.modules, missing, None)  # as if not installed
    out = tmp_path / "out"
    if command == "export":
        code = export_main([f"checkpoint={SHIPPED}", "format=onnx", f"out={out}.onnx"])
    else:
        code = replay_main([f"bag={tmp_path}", f"policy={ROOT / 'pretrained' / 'mrta_full_task_actor.onnx'}", f"out={out}"])
    err = capsys.readouterr().err.strip()
    assert code == 2 and f"needs {missing}" in err and f"mrta[{extra}]" in err and len(err.splitlines()) == 1, err
    assert not list(tmp_path.iterdir())


# -- one run directory, one writer -----------------------------------------------------------------
def test_a_second_training_process_on_a_running_directory_is_refused(tmp_path, capsys):
    assert train_main(["preset=smoke", f"runs_dir={tmp_path}", "exp_name=r"]) == 0
    holder = subprocess.Popen([sys.executable, "-c", (
        f"import sys, time; sys.path.insert(0, {str(ROOT)!r})\n"
        "from mrta.train.checkpoint import RunLock\n"
        f"lock = RunLock({str(tmp_path / 'r')!r}); print('locked', flush=True); time.sleep(600)")],
        stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "locked"
        before = (tmp_path / "r" / "checkpoints" / "last.pt").read_bytes()
        err = one_line_error(capsys, train_main(["preset=smoke", f"runs_dir={tmp_path}", "exp_name=r", "resume=auto"]))
        assert f"in use by another training process (pid {holder.pid})" in err
        assert (tmp_path / "r" / "checkpoints" / "last.pt").read_bytes() == before
    finally:
        holder.send_signal(signal.SIGKILL)
        holder.wait()
    # the killed holder leaves the lock file behind, but not the lock
    assert (tmp_path / "r" / ".lock").exists()
    RunLock(tmp_path / "r").release()
    assert train_main(["preset=smoke", f"runs_dir={tmp_path}", "exp_name=r", "resume=auto",
                       "collector.total_frames=768"]) == 0


# -- a disk that refuses writes ------------------------------------------------------------------
def test_a_full_disk_stops_training_with_the_previous_checkpoint_intact(tmp_path, capsys, monkeypatch):
    import mrta.train.checkpoint as ckpt

    real_save, calls = torch.save, []

    def save(obj, f, *args, **kwargs):
        calls.append(1)
        if len(calls) > 2:  # iteration 1 writes last.pt and ckpt_*.pt; iteration 2 finds the disk full
            raise OSError(errno.ENOSPC, "No space left on device")
        return real_save(obj, f, *args, **kwargs)

    monkeypatch.setattr(ckpt.torch, "save", save)
    err = one_line_error(capsys, train_main(["preset=smoke", f"runs_dir={tmp_path}", "exp_name=full"]), expected=4)
    assert "could not write checkpoint" in err and "No space left on device" in err and "intact" in err
    monkeypatch.setattr(ckpt.torch, "save", real_save)
    d = tmp_path / "full" / "checkpoints"
    assert load(d / "last.pt")["counters"]["frames"] == 256  # the first iteration's, loadable
    assert not [p for p in d.iterdir() if p.name.endswith(".tmp")]
    assert CheckpointManager(d, 2).latest() == d / "last.pt"


def test_a_full_disk_while_writing_the_report_leaves_no_report(tmp_path, capsys, monkeypatch):
    real = Path.write_text

    def write_text(self, *args, **kwargs):
        if self.name == "report.json.tmp":
            raise OSError(errno.ENOSPC, "No space left on device")
        return real(self, *args, **kwargs)

    monkeypatch.setattr(Path, "write_text", write_text)
    out = tmp_path / "ev"
    code = eval_main(["policy=random", "scenario=single", "episodes=2", "num_envs=2", f"out={out}",
                      "plot_episodes=0", "gif_episodes=0", "progress_bar=false"])
    err = one_line_error(capsys, code, expected=4)
    assert "No space left on device" in err and not out.exists()  # nothing half-written stays
    monkeypatch.undo()
    assert eval_main(["policy=random", "scenario=single", "episodes=2", "num_envs=2", f"out={out}",
                      "plot_episodes=0", "gif_episodes=0", "progress_bar=false"]) == 0  # the same command again


# -- an interrupted evaluation ---------------------------------------------------------------------
def interrupt(script: str, args: list[str], sig: signal.Signals, after: float | str) -> tuple[int, str]:
    """Start ``scripts/<script>.py args`` as a terminal would, send ``sig`` after ``after`` s (a
    number) or once ``after`` (a string) has appeared on its stderr; returns the exit code and
    stderr."""
    import threading

    proc = subprocess.Popen([sys.executable, str(ROOT / "scripts" / f"{script}.py"), *args],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                            # a background shell starts its jobs with SIGINT ignored; a terminal's Ctrl-C does not
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    err: list[str] = []
    reader = threading.Thread(target=lambda: err.extend(iter(lambda: proc.stderr.read(1), "")), daemon=True)
    reader.start()
    if isinstance(after, str):
        deadline = time.monotonic() + 120
        while after not in "".join(err) and proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.05)
        assert after in "".join(err), "".join(err)
    else:
        time.sleep(after)
    proc.send_signal(sig)
    proc.wait(timeout=120)
    reader.join(timeout=10)
    return proc.returncode, "".join(err)


# 0.5 s: still importing torch; "/400": the progress bar is up, episodes are running
@pytest.mark.parametrize(("sig", "after"), [(signal.SIGINT, "/400"), (signal.SIGTERM, "/400"), (signal.SIGTERM, 0.5)])
def test_an_interrupted_evaluation_writes_no_report(tmp_path, sig, after):
    out = tmp_path / "ev"
    code, err = interrupt("eval", ["policy=greedy", "episodes=400", "num_envs=4", "compile=false", f"out={out}",
                                   "progress_bar=true"], sig, after)
    assert code == 130, err
    assert err.strip().splitlines()[-1] == "eval: interrupted: no report.json written" and "Traceback" not in err
    assert not (out / "report.json").exists() and not list(out.glob("*.tmp"))


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_training_interrupted_while_it_starts_ends_in_one_line(tmp_path, sig):
    code, err = interrupt("train", ["preset=smoke", f"runs_dir={tmp_path}", "exp_name=r"], sig, 0.5)
    assert code == 130, err
    assert err.strip().splitlines() == ["mrta-train: interrupted while starting: no iteration ran"]


# -- fuzzed scenario and curriculum dictionaries -----------------------------------------------------
SECTIONS = {
    "arena": ["size"], "robots": ["slots", "count", "radius", "max_linear_speed", "max_reverse_speed", "max_angular_speed",
               "stop_distance", "mover_shield", "mover_shield_margin", "mover_shield_delay", "mover_shield_seen_only",
               "mover_shield_position_noise", "mover_shield_velocity_noise"],
    "goals": ["slots", "count", "tolerance", "resample", "resample_every"],
    "static_obstacles": ["circles", "boxes", "circle_radius", "box_half_size", "rotate_boxes", "circle_slots", "box_slots"],
    "moving_obstacles": ["count", "radius", "speed", "motion", "slots"],
    "spawn": ["obstacle_gap", "robot_clearance", "goal_clearance", "min_robot_goal_distance", "moving_clearance"],
    "episode": ["t_max", "control_period", "collision_rule"], "lidar": ["beams", "range_min", "range_max", "noise_std"],
    "observation": ["history", "lidar_bins", "claimed_flags", "hide_claimed"],
    "reward": ["goal", "goal_unmatched", "occupied_goal", "collision", "terms"], "sim": ["backend", "compile"],
}
garbage = st.recursive(
    st.none() | st.booleans() | st.integers(-10, 400) | st.floats(allow_nan=True, allow_infinity=True)
    | st.text(max_size=8) | st.sampled_from(["bounce", "waypoints", "end_agent", "auto", "torch", "every_episode"]),
    lambda inner: st.lists(inner, max_size=3) | st.dictionaries(st.text(max_size=6), inner, max_size=3),
    max_leaves=6,
)
plausible = st.one_of(st.integers(0, 12), st.floats(0.0, 6.0), garbage)
section = st.sampled_from(sorted(SECTIONS)).flatmap(
    lambda s: st.tuples(st.just(s), st.dictionaries(st.sampled_from([*SECTIONS[s], "bogus"]), plausible, max_size=3)))
scenarios = st.lists(section, max_size=4).map(dict) | st.dictionaries(st.text(max_size=6), garbage, max_size=2)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(scenarios)
def test_fuzzed_scenarios_are_accepted_and_spawn_or_rejected_naming_a_key(data):
    data = {k: v for k, v in data.items() if k != "sim"} | {"sim": {"compile": False}}  # never compile in the fuzz
    try:
        spec = load_scenario("full", **data)
    except ScenarioError as e:
        assert str(e).strip() and "\n" not in str(e)
        return
    try:
        MultiRobotEnv(spec, num_envs=2)  # spawns once
    except ScenarioError as e:  # SpawnError: too crowded to place everything
        assert "could not place" in str(e) or "too small" in str(e), e


stage = st.fixed_dictionaries(
    {"name": st.text(min_size=1, max_size=5) | garbage},
    optional={"scenario": st.lists(section, max_size=2).map(dict) | garbage,
              "completion_criteria": st.fixed_dictionaries(
                  {"measure": st.sampled_from(["success_rate", "mean_reward", "nope"]) | garbage,
                   "threshold": plausible}, optional={"window": plausible}) | garbage,
              "replay": plausible, "max_frames": plausible, "extra": garbage})
curricula = st.fixed_dictionaries({"stages": st.lists(stage, max_size=3) | garbage}, optional={"name": garbage, "x": garbage})


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(curricula)
def test_fuzzed_curricula_are_accepted_or_rejected_with_a_config_error(data):
    try:
        load_curriculum(data, load_scenario("full", sim={"compile": False}))
    except ConfigError as e:
        assert str(e).strip() and "\n" not in str(e)


# -- soak ------------------------------------------------------------------------------------------
@pytest.mark.slow
def test_memory_is_flat_over_a_million_training_steps():
    """The default preset on the full task for 10^6 environment steps (about 60 iterations).
    Bound: one leaked rollout batch per iteration (16,384 steps x 4 robots, observation and
    next observation, ~5 KB per agent-step at one frame) would grow RSS by ~300 MB per
    iteration; a fitted growth below 100 MB over the ~55 iterations after warm-up rules out any
    per-iteration leak above ~2 MB. benchmarks/RESULTS.md has the 10^7-step run."""
    sys.path.insert(0, str(ROOT / "benchmarks"))
    from bench_soak import soak

    s = soak(1_000_000, ["collector.threads_per_worker=1"], warmup=5)
    growth = s.slope_mb_per_million * (s.frames[-1] - s.frames[5]) / 1e6
    assert abs(growth) < 100, (s.rss[5], s.rss[-1], growth)
    assert max(s.fds[5:]) - s.fds[5] <= 4  # no descriptor leak (a few for the logger's files)


def test_interrupts_are_held_until_the_block_ends():
    """``held_interrupts``: a signal in the block lets it finish, then raises one
    ``KeyboardInterrupt``; the handlers before it are back; an ignored signal stays ignored."""
    from mrta.config import held_interrupts

    before = signal.getsignal(signal.SIGINT)
    ran_on = False
    with pytest.raises(KeyboardInterrupt, match="SIGTERM"):
        with held_interrupts():
            os.kill(os.getpid(), signal.SIGTERM)
            os.kill(os.getpid(), signal.SIGINT)
            ran_on = True
    assert ran_on and signal.getsignal(signal.SIGINT) is before
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        with held_interrupts():
            os.kill(os.getpid(), signal.SIGINT)
    finally:
        signal.signal(signal.SIGINT, previous)
