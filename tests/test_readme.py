"""The README's usage snippets, run as a user would paste them (in a fresh directory that has
the repository's ``pretrained/``)."""

import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SECTIONS = ("## The environment in five lines", "## Use it from gymnasium, PettingZoo, TorchRL, a robot, a bag")


def blocks(lang: str) -> list[str]:
    text = (ROOT / "README.md").read_text()
    out = []
    for title in SECTIONS:
        assert title in text, title
        body = text.split(title, 1)[1].split("\n## ", 1)[0]
        out += re.findall(rf"```{lang}\n(.*?)```", body, flags=re.S)
    return out


@pytest.fixture
def workdir(tmp_path):
    (tmp_path / "pretrained").symlink_to(ROOT / "pretrained")
    return tmp_path


@pytest.mark.parametrize("index", range(5))
def test_readme_python_snippet_runs(workdir, index):
    code = blocks("python")
    assert len(code) == 5  # the environment, gymnasium, PettingZoo, TorchRL, the runner
    res = subprocess.run([sys.executable, "-c", code[index]], cwd=workdir, capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr[-3000:]


def test_readme_bag_command_runs(workdir):
    from test_deploy import record, write_bag

    (cmd,) = blocks("bash")
    write_bag(workdir / "tb3_episode", record(seed=1, episodes=1)[0][:30], [f"tb3_{i}" for i in range(4)])
    args = cmd.strip().split()
    assert args[:2] == ["python", "scripts/replay_bag.py"]
    res = subprocess.run([sys.executable, str(ROOT / args[1]), *args[2:]], cwd=workdir, capture_output=True, text=True,
                         timeout=300)
    assert res.returncode == 0 and "30 control steps" in res.stdout, res.stderr
    assert (workdir / "tb3_commands").is_dir()


def test_readme_layout_table_matches_the_tree():
    """Every path the layout table names exists, and every module of the package is in it (by
    itself or by its directory)."""
    text = (ROOT / "README.md").read_text().split("## Layout", 1)[1].split("\n## ", 1)[0]
    paths = re.findall(r"^\| `([^`]+)` \|", text, flags=re.M)
    assert paths, "no layout table"
    missing = [p for p in paths if not (ROOT / p).exists()]
    assert not missing, f"the layout table names paths that do not exist: {missing}"
    named = {p.rstrip("/") for p in paths}
    unlisted = [str(m.relative_to(ROOT)) for m in sorted((ROOT / "mrta").rglob("*.py"))
                if m.name != "__init__.py" and str(m.relative_to(ROOT)) not in named
                and str(m.parent.relative_to(ROOT)) not in named]
    assert not unlisted, f"modules missing from the README layout table: {unlisted}"
    rows = dict(re.findall(r"^\| `([^`]+)` \|(.*)$", text, flags=re.M))
    tracked = subprocess.run(["git", "ls-files"], cwd=ROOT, capture_output=True, text=True)
    assert tracked.returncode == 0, f"the tests run in a git checkout: git ls-files failed: {tracked.stderr}"
    files = tracked.stdout.split()
    top = {f.split("/")[0] + ("/" if "/" in f else "") for f in files} - {".gitattributes", ".gitignore", "README.md"}
    uncovered = sorted(t for t in top if not any(p == t or p.startswith(t) for p in rows))
    assert not uncovered, f"top-level entries missing from the README layout table: {uncovered}"
    # the files of a directory row are named in it, by file name or (configs) by stem
    for folder in ("scripts/", "benchmarks/", "configs/scenarios/", "configs/train/", "configs/curriculum/"):
        names = re.findall(r"`([^`]+)`", rows[folder])
        unnamed = [f for f in files if f.startswith(folder) and "/" not in f[len(folder):]
                   and Path(f).name not in names and Path(f).stem not in names]
        assert not unnamed, f"the README layout row {folder} does not name {unnamed}"


def test_a_rollout_into_the_previous_ones_memory_reads_as_a_new_one():
    """The README's loop of rollouts with ``out=``: the same values as a rollout into new memory."""
    import torch

    from mrta.envs import make_env

    env = make_env("full", num_envs=16, sim={"compile": False})

    def rollout(out=None):
        env.set_seed(3)
        torch.manual_seed(3)  # the random actions
        return env.rollout(100, break_when_any_done=False, out=out)

    fresh = rollout()
    kept = rollout().zero_()
    again = rollout(out=kept)
    assert again is kept and (again == fresh).all()
    assert fresh["next", "done"].any()  # episodes ended and restarted inside it
