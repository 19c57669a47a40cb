"""Policy inference latency for one robot's action, batch 1, CPU (issue target: <= 0.3 ms for
the paper-size network; the paper reports 63.7 ms).

For each model preset with its scenario (``default`` on ``full`` with 90 lidar bins as trained,
``paper`` on ``paper.yaml``: 75 frames, 360 beams), times one greedy action of one robot
through: the torchrl policy module (TensorDict in and out), the plain ``RobotActor``, and what
``scripts/export.py`` writes (``inference_actor``: input scales folded into the first layers,
circular padding as concatenation) as a TorchScript trace and as ONNX under onnxruntime with 1
and 2 intra-op threads; "ONNX as trained" is the plain ``RobotActor`` exported, for the ratio.
Median of ``--calls`` calls after a warm-up, one torch thread.

    python benchmarks/bench_inference.py --calls 2000
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

import torch
from tensordict import TensorDict
from tensordict.nn import set_composite_lp_aggregate
from torchrl.envs.utils import ExplorationType, set_exploration_type

from mrta.envs import make_env
from mrta.eval.export import example_inputs, inference_actor, robot_actor
from mrta.models import ObservationShapes, count_parameters, make_actor_critic

CASES = {"default": ("full", {"observation": {"lidar_bins": 90}}), "paper": ("paper", {})}


def median_ms(fn, calls: int) -> float:
    for _ in range(min(100, calls)):
        fn()
    times = []
    for _ in range(calls):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return 1e3 * statistics.median(times)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--calls", type=int, default=2000)
    a = p.parse_args()
    torch.set_num_threads(1)
    print("| preset | parameters | torchrl policy (TensorDict) | RobotActor (eager) | TorchScript | "
          "ONNX as trained, 1 thread | ONNX, 1 thread | ONNX, 2 threads |")
    print("| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: |")
    with set_composite_lp_aggregate(False):  # per-head log-probs, as the trainer's policy runs
        for preset, (scenario, overrides) in CASES.items():
            print(time_preset(preset, scenario, overrides, a.calls))


def time_preset(preset: str, scenario: str, overrides: dict, calls: int) -> str:
    """One table row: the ways of running one robot's greedy action."""
    import onnxruntime as ort

    env = make_env(scenario, num_envs=1, **overrides)
    shapes = ObservationShapes.from_spec(env.observation_spec)
    model = make_actor_critic(shapes, preset=preset, action_spec=env.full_action_spec).eval()
    policy = model.get_policy_operator()
    td = env.reset()
    one = TensorDict({"agents": td["agents"][:, :1]}, batch_size=[1])  # one robot, batch 1
    actor, deployed = robot_actor(model), inference_actor(model)
    x = example_inputs(shapes, (1,))
    scripted = torch.jit.trace(deployed, x)
    sessions = {}
    with tempfile.TemporaryDirectory() as d:
        for name, module in (("trained", actor), ("deployed", deployed)):
            path = Path(d) / f"{name}.onnx"
            with torch.no_grad():  # the unfolded actor pools by windows without autograd (exportable)
                torch.onnx.export(module, x, str(path), input_names=actor.input_names, dynamo=True,
                                  external_data=False, verbose=False)
            for threads in (1,) if name == "trained" else (1, 2):
                opts = ort.SessionOptions()
                opts.intra_op_num_threads = threads
                sessions["trained" if name == "trained" else str(threads)] = ort.InferenceSession(str(path), opts)
    feed = {n: v.numpy() for n, v in zip(actor.input_names, x, strict=True)}
    with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
        t_policy = median_ms(lambda: policy(one.clone(False)), calls)
        t_eager = median_ms(lambda: actor(*x), calls)
        t_script = median_ms(lambda: scripted(*x), calls)
    t_onnx = {name: median_ms(lambda s=s: s.run(None, feed), calls) for name, s in sessions.items()}
    return (f"| {preset} | {count_parameters(model):,} | {t_policy:.3f} ms | {t_eager:.3f} ms | {t_script:.3f} ms | "
            f"{t_onnx['trained']:.3f} ms | {t_onnx['1']:.3f} ms | {t_onnx['2']:.3f} ms |")

if __name__ == "__main__":
    main()
