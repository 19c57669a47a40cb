"""Helpers to build hand-made situations: an arena with known poses, obstacles and goals."""

from __future__ import annotations

import atexit
import functools
import math
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

# scenarios default to sim.compile=auto; the suite builds hundreds of short-lived environments,
# which compiling would slow down: they run eagerly unless a test asks for compile=true
os.environ.setdefault("MRTA_SIM_COMPILE", "0")

import pytest  # noqa: E402
import torch  # noqa: E402

from mrta.envs import MultiRobotEnv, load_scenario  # noqa: E402

SHIPPED_ACTOR = Path(__file__).resolve().parents[1] / "pretrained" / "mrta_full_task_actor.onnx"


@functools.cache
def policy_alone(actor: Path = SHIPPED_ACTOR) -> Path:
    """A copy of the ONNX ``actor`` whose ``mrta.scenario`` metadata has the safety layers off:
    the network alone, as it trained (``PolicyRunner`` on it commands the policy's own actions)."""
    import json
    import tempfile

    import onnx

    from mrta.deploy.runner import without_layers

    model = onnx.load(str(actor))
    for prop in model.metadata_props:
        if prop.key == "mrta.scenario":
            prop.value = json.dumps(without_layers(json.loads(prop.value)))
    out = Path(tempfile.mkdtemp(prefix="mrta-alone-")) / actor.name
    atexit.register(shutil.rmtree, out.parent, True)
    onnx.save(model, str(out))
    return out


MID = 8  # the action bin that maps to 0 (17 bins)
MAX = 16  # the action bin that maps to +1


def empty_env(num_envs: int = 1, **overrides) -> MultiRobotEnv:
    """Nothing active but one robot and one goal, with one slot of every obstacle kind to fill by hand."""
    base = {
        "robots": {"count": 1},
        "goals": {"count": 1, "resample": "every_episode"},
        "static_obstacles": {"circles": 0, "boxes": 0, "circle_slots": 1, "box_slots": 1},
        "moving_obstacles": {"count": 0, "slots": 1},
    }
    for k, v in overrides.items():
        base[k] = {**base.get(k, {}), **v} if isinstance(v, dict) else v
    env = MultiRobotEnv(load_scenario("single", **base), num_envs=num_envs)
    env.set_seed(0)
    env.reset()
    return env


def place(env: MultiRobotEnv, *, robots=(), goals=(), circle=None, box=None, moving=None, b: int = 0):
    """Put robots ``(x, y, yaw)``, goals ``(x, y)``, a cylinder ``(x, y, r)``, a box
    ``(x, y, hx, hy, yaw)`` and a moving cylinder ``(x, y, r, vx, vy)`` in arena ``b``, deactivating
    the rest, then refresh the observation."""
    w = env.world
    w.robot_active[b] = False
    w.robot_done[b] = False
    w.robot_pos[b] = -100.0
    for i, (x, y, yaw) in enumerate(robots):
        w.robot_pos[b, i] = torch.tensor([x, y])
        w.robot_yaw[b, i] = yaw
        w.robot_active[b, i] = True
    w.goal_active[b] = False
    w.goal_owner[b] = -1
    w.goal_pos[b] = -100.0
    for g, (x, y) in enumerate(goals):
        w.goal_pos[b, g] = torch.tensor([x, y])
        w.goal_active[b, g] = True
    w.circ_active[b] = circle is not None
    if circle is not None:
        w.circ_pos[b, 0] = torch.tensor(circle[:2])
        w.circ_r[b, 0] = circle[2]
    w.box_active[b] = box is not None
    if box is not None:
        w.box_pos[b, 0] = torch.tensor(box[:2])
        w.box_half[b, 0] = torch.tensor(box[2:4])
        w.box_yaw[b, 0] = box[4]
    w.mov_active[b] = moving is not None
    if moving is not None:
        w.mov_pos[b, 0] = torch.tensor(moving[:2])
        w.mov_r[b, 0] = moving[2]
        w.mov_vel[b, 0] = torch.tensor(moving[3:5])
    w.time[b] = 0.0
    return env.refresh()


def act(env: MultiRobotEnv, linear, angular):
    """An action tensordict with the same bins for every robot (or per-robot lists)."""
    td = env.full_action_spec.zero()
    B, R = env.batch_size[0], env.R
    td["agents", "action", "linear"] = torch.as_tensor(linear).expand(B, R).clone()
    td["agents", "action", "angular"] = torch.as_tensor(angular).expand(B, R).clone()
    return td


def step(env: MultiRobotEnv, linear=MID, angular=MID):
    return env.step(act(env, linear, angular))["next"]


@pytest.fixture
def pi():
    return math.pi


def train_then_sigterm(args: list[str], run_dir: Path) -> tuple[int, str, str]:
    """Run ``scripts/train.py args`` in a child process, SIGTERM it once its first iteration is
    logged under ``run_dir``; returns its exit status, stdout and stderr."""
    script = Path(__file__).resolve().parents[1] / "scripts" / "train.py"
    proc = subprocess.Popen([sys.executable, str(script), *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    fps = run_dir / "logs" / "scalars" / "train" / "fps.csv"
    deadline = time.time() + 240
    while not fps.exists() and time.time() < deadline and proc.poll() is None:
        time.sleep(0.2)
    assert fps.exists(), proc.communicate()[1]
    proc.send_signal(signal.SIGTERM)
    out, err = proc.communicate(timeout=120)
    return proc.returncode, out, err
