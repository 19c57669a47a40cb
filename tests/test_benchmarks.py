"""The benchmark scripts run as their docstrings say (tiny sizes: a smoke run, not a timing)."""

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_bench_env_reports_every_mode():
    modes = ["raw", "step", "rollout", "reused"]
    out = subprocess.run(
        [sys.executable, str(ROOT / "benchmarks" / "bench_env.py"), "--modes", *modes, "--sizes", "2", "--steps", "3",
         "--repeats", "1", "--threads", "1", "--no-compile"],
        capture_output=True, text=True, timeout=600,
    )
    assert out.returncode == 0, out.stderr
    rows = [line.split("|")[1:-1] for line in out.stdout.splitlines()[2:]]
    assert [r[0].strip() for r in rows] == modes, out.stdout
    assert all(float(r[2].replace(",", "")) > 0 for r in rows), out.stdout
    assert all(r[5].strip() == "-" or r[5].strip().endswith("%") for r in rows), out.stdout  # host CPU steal


def test_bench_step_parts_times_the_simulator_parts():
    out = subprocess.run(
        [sys.executable, str(ROOT / "benchmarks" / "bench_step_parts.py"), "--size", "2", "--steps", "3",
         "--repeats", "1", "--threads", "1", "--no-compile"],
        capture_output=True, text=True, timeout=600,
    )
    assert out.returncode == 0, out.stderr
    lines = out.stdout.splitlines()
    parts = {line.split("|")[1].strip(" ."): line.split("|")[2] for line in lines[3:] if line.startswith("|")}
    for part in ("_step", "world.lidar", "backend.integrate", "rewards", "_reset", "spawner.episode"):
        assert float(parts[part]) > 0, out.stdout
    assert lines[-1].startswith("host CPU steal:"), out.stdout


def test_bench_lidar_conv_times_both_paths():
    out = subprocess.run(
        [sys.executable, str(ROOT / "benchmarks" / "bench_lidar_conv.py"), "--preset", "smoke", "--repeats", "1"],
        capture_output=True, text=True, timeout=600,
    )
    assert out.returncode == 0, out.stderr
    lines = out.stdout.splitlines()
    assert lines[0].startswith("preset=smoke") and " 2 lidar convolutions" in lines[0], out.stdout
    rows = {line.split("|")[1].strip(): line.split("|")[2:5] for line in lines[3:5]}
    assert set(rows) == {"update", "forward"}, out.stdout
    assert all(float(v) > 0 for r in rows.values() for v in r[:2]), out.stdout
    assert lines[-1].startswith("host CPU steal:"), out.stdout


def test_bench_runner_times_the_robot_step_alone_and_with_the_default_layers():
    out = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "bench_runner.py"), "--steps", "20", "--warmup", "2"],
                         capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr
    rows = [line.split("|")[1:-1] for line in out.stdout.splitlines()[2:]]
    assert [r[0].strip().split(":")[0] for r in rows] == ["the network alone", "the default"], out.stdout
    assert all(0 < float(r[1]) <= float(r[2]) for r in rows), out.stdout
