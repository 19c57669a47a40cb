"""Same seed, same actions, same rollout: a stored recording guards refactors of the simulator.

``tests/data/rollouts.pt`` holds, for each backend, a short rollout of the full scene (4 arenas,
4 s episodes that a collision ends, and arenas reset by hand mid-rollout) under fixed random actions:
the layout after every reset and, every step, poses, goal owners, rewards and done flags. A
change that alters any of it fails here; re-record (``python tests/test_rollout_fixture.py``) only
for an intended change of the dynamics, and say so in the commit.
"""

from __future__ import annotations

import sys
from pathlib import Path

import pytest
import torch

FIXTURE = Path(__file__).parent / "data" / "rollouts.pt"
BACKENDS = ("torch", "pymunk")
STEPS = 80
PARTIAL = {15: [0, 2], 55: [1]}
"""Steps at which these arenas are reset by hand (``_reset``)."""
LAYOUT = ("goal_pos", "circ_pos", "circ_r", "box_pos", "box_half", "box_yaw", "mov_vel")
STEP = ("robot_pos", "robot_yaw", "goal_owner", "robot_done", "mov_pos")


def record(backend: str) -> dict[str, torch.Tensor]:
    from mrta.envs import make_env

    env = make_env("full", num_envs=4, sim={"backend": backend, "compile": False}, episode={"t_max": 4.0, "collision_rule": "end_episode"},
                   lidar={"beams": 36})
    env.set_seed(123)
    td = env.reset()
    gen = torch.Generator().manual_seed(7)
    w = env.world
    out: dict[str, list[torch.Tensor]] = {k: [] for k in (*LAYOUT, *STEP, "reward", "done", "lidar")}
    for k in LAYOUT:
        out[k].append(getattr(w, k).clone())
    for t in range(STEPS):
        if t in PARTIAL:  # some arenas start over mid-rollout, the others go on
            mask = torch.zeros(4, 1, dtype=torch.bool)
            mask[PARTIAL[t]] = True
            td = env.reset(td.set("_reset", mask))
        action = env.full_action_spec.zero()
        for name in ("linear", "angular"):
            key = ("agents", "action", name)
            action[key] = torch.randint(0, 17, action[key].shape, generator=gen)
        td = td.update(action)
        stepped, td = env.step_and_maybe_reset(td)  # td: the next step's input, reset where done
        for k in STEP:
            out[k].append(getattr(w, k).clone())
        for k in LAYOUT:
            out[k].append(getattr(w, k).clone())
        out["reward"].append(stepped["next", "agents", "reward"].clone())
        out["done"].append(stepped["next", "done"].clone())
        out["lidar"].append(stepped["next", "agents", "observation", "lidar"].clone())
    return {k: torch.stack(v) for k, v in out.items()}


@pytest.fixture(scope="module")
def stored():
    return torch.load(FIXTURE, weights_only=True)


@pytest.mark.parametrize("backend", BACKENDS)
def test_rollout_matches_the_recording(stored, backend):
    now, then = record(backend), stored[backend]
    assert then["done"].any(), "the recording has no episode end"
    for k in then:  # events exactly; positions, rewards, ranges within 1e-5 (a CPU's sin may differ by an ulp)
        if then[k].is_floating_point():
            torch.testing.assert_close(now[k], then[k], rtol=0, atol=1e-5, msg=k)
        else:
            assert torch.equal(now[k], then[k]), k


if __name__ == "__main__":
    FIXTURE.parent.mkdir(exist_ok=True)
    torch.save({b: record(b) for b in BACKENDS}, FIXTURE)
    print(f"wrote {FIXTURE} ({FIXTURE.stat().st_size / 1e3:.0f} kB)", file=sys.stderr)
