"""What each curriculum stage costs: ``env.rollout`` env-steps/s per stage, in the training world
(the scenario's slots, the stage set as the trainer sets it) and in a world sized to the stage.

For every stage of ``--curriculum`` on the collectors' environment of ``--preset`` (``env.scenario``
with ``env.overrides`` and the curriculum's slots, as the trainer builds it; 90 lidar bins and
``env.compile`` for the default preset):

  training   the full-slot world with ``set_stage(**stage_kwargs(i))``, replayed stages included:
             what training runs
  stage      the full-slot world with the stage alone (no replay)
  sized      a world whose robot, goal and obstacle slots are the stage's counts, nothing unused

``stage / sized`` near 1 means unused slots cost nothing. One process per (stage, world) so
compilation and memory are its own; the number is the median of ``--repeats`` rollouts of
``--steps`` steps after a warm-up that pays the compile. Usage:

    python benchmarks/bench_stages.py                       # the table in benchmarks/RESULTS.md
    python benchmarks/bench_stages.py --stages 0 6 --worlds training --threads 1
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import time

WORLDS = ("training", "stage", "sized")


def _world(preset: str, curriculum: str, stage: int, world: str) -> tuple[object, dict]:
    """The training scenario, and the ``set_stage`` arguments of ``stage`` in ``world``."""
    from mrta.config import merge
    from mrta.curriculum import CurriculumScheduler, load_curriculum
    from mrta.envs import load_scenario
    from mrta.train.config import env_overrides, load_train_config

    cfg = load_train_config([f"preset={preset}", f"curriculum={curriculum}"])
    # the collectors' environment, as the trainer builds it (curriculum slots, single frames)
    over = merge(env_overrides(cfg), {"observation": {"history": 1}, "sim": {"compile": cfg.env.compile}})
    spec = load_scenario(cfg.env.scenario, **over)
    kwargs = CurriculumScheduler(load_curriculum(cfg.curriculum, spec)).stage_kwargs(stage)
    if world == "training":
        return spec, kwargs
    alone = {"stage": kwargs["stage"], "stage_id": stage}
    if world == "stage":
        return spec, alone
    st = load_scenario(spec, **kwargs["stage"])
    sized = merge(kwargs["stage"], {
        "robots": {"slots": st.robots.count}, "goals": {"slots": st.goals.count},
        "static_obstacles": {"circle_slots": st.static_obstacles.circles, "box_slots": st.static_obstacles.boxes},
        "moving_obstacles": {"slots": st.moving_obstacles.count},
    })
    return load_scenario(spec, **sized), {"stage": {}, "stage_id": stage}


def run_one(preset: str, curriculum: str, stage: int, world: str, num_envs: int, steps: int, repeats: int,
            threads: int) -> dict:
    import torch

    from mrta.envs import MultiRobotEnv

    torch.set_num_threads(threads)
    spec, kwargs = _world(preset, curriculum, stage, world)
    env = MultiRobotEnv(spec, num_envs=num_envs)
    env.set_stage(**kwargs)
    env.set_seed(0)
    env.reset()
    env.rollout(steps, break_when_any_done=False)  # warm-up: compilation, allocator
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        env.rollout(steps, break_when_any_done=False)
        times.append(time.perf_counter() - t)
    return {"stage": stage, "world": world, "env_steps_per_s": num_envs * steps / statistics.median(times)}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--preset", default="default", help="training preset (its env.scenario and env.overrides)")
    p.add_argument("--curriculum", default="default")
    p.add_argument("--stages", nargs="+", type=int, default=None, help="stage indices (default: all)")
    p.add_argument("--worlds", nargs="+", choices=WORLDS, default=list(WORLDS))
    p.add_argument("--num-envs", type=int, default=512)
    p.add_argument("--steps", type=int, default=40, help="steps per timed rollout")
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--threads", type=int, default=1, help="torch threads")
    p.add_argument("--one", nargs=2, metavar=("STAGE", "WORLD"), help=argparse.SUPPRESS)
    a = p.parse_args()
    if a.one:
        print(json.dumps(run_one(a.preset, a.curriculum, int(a.one[0]), a.one[1], a.num_envs, a.steps, a.repeats,
                                 a.threads)))
        return
    if a.stages is None:
        from mrta.curriculum import load_curriculum

        a.stages = list(range(len(load_curriculum(a.curriculum).stages)))
    print("| stage | " + " | ".join(f"{w} env-steps/s" for w in a.worlds) + " | stage / sized |")
    print("| --- | " + " | ".join("---:" for _ in a.worlds) + " | ---: |")
    for stage in a.stages:
        rates = {}
        for world in a.worlds:
            cmd = [sys.executable, __file__, "--one", str(stage), world, "--preset", a.preset, "--curriculum",
                   a.curriculum, "--num-envs", str(a.num_envs), "--steps", str(a.steps), "--repeats",
                   str(a.repeats), "--threads", str(a.threads)]
            res = subprocess.run(cmd, capture_output=True, text=True)
            if res.returncode != 0:
                sys.exit(f"stage {stage}, world {world} failed:\n{res.stderr[-3000:]}")
            out = res.stdout
            rates[world] = json.loads(out.strip().splitlines()[-1])["env_steps_per_s"]
        ratio = f"{rates['stage'] / rates['sized']:.2f}" if {"stage", "sized"} <= rates.keys() else ""
        print(f"| {stage} | " + " | ".join(f"{rates[w]:,.0f}" for w in a.worlds) + f" | {ratio} |", flush=True)


if __name__ == "__main__":
    main()
