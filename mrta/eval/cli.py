"""``python scripts/eval.py checkpoint=PATH episodes=N seed=S scenario=full policy=checkpoint out=DIR``

Runs a learned policy (``policy=checkpoint``) or a classical baseline (``policy=orca``, ``hl``,
``hrvo``: Hungarian assignment + a navground behaviour, needs ``pip install 'mrta[baselines]'``;
``hungarian``, ``greedy``: assignment + dynamic window; ``random``) through the same environment
and harness, and writes ``DIR/report.json``, ``DIR/report.md``, ``DIR/episodes.jsonl`` (one
record per episode, for paired comparisons), trajectory plots and an episode GIF; prints the
tables.
``backend=pymunk`` runs the same episodes with contact physics (docs/pymunk.md), and
``sim_to_sim=true`` runs them on both backends and reports the success gap.
Every argument is checked before anything is written; an existing report is never overwritten.
"""

from __future__ import annotations

import json
import math
import signal
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from mrta.config import (
    ConfigError,
    Seed,
    build,
    cli_args,
    merge,
    nest,
    new_output,
    parse_overrides,
    print_result,
    require_extra,
    sigterm_as_interrupt,
    to_dict,
    undone_on_failure,
)
from mrta.eval.navground import BEHAVIORS, TUNED, NavgroundParams
from mrta.eval.runner import PROTOCOLS
from mrta.host import StealMeter


@dataclass(frozen=True)
class EvalConfig:
    policy: Literal["checkpoint", "orca", "hl", "hrvo", "hungarian", "greedy", "random"] = "checkpoint"
    """The learned policy of `checkpoint`, or a baseline (mrta.eval.navground, mrta.eval.baselines)."""
    info: Literal["privileged", "lidar"] = "privileged"
    """orca/hl/hrvo: what the behaviour knows; privileged: true poses and velocities of everything;
    lidar: the robot's own scan and pose (obstacles clustered and tracked; mrta.eval.navground)."""
    quantize: bool = True
    """orca/hl/hrvo: send commands through the nearest of the 17 x 17 action bins (false: the twist itself)."""
    navground: dict[str, Any] = field(default_factory=dict)
    """orca/hl/hrvo: behaviour parameters (mrta.eval.navground.NavgroundParams: horizon, safety_margin,
    tau, time_horizon, aperture, effective_center) on top of the values tuned for that behaviour
    on validation episodes (TUNED)."""
    checkpoint: str | None = None
    """A training checkpoint (.pt); required for policy=checkpoint."""
    deploy: bool = True
    """policy=checkpoint: run it under its env.deploy overrides (by default the safety layers under
    the policy, mrta/train/config.py); false: the policy alone, as it trained."""
    episodes: int = 100
    """Episodes to run (all arenas together)."""
    seed: Seed = 12345
    """Seeds the layouts: the same seed gives every policy the same episodes."""
    scenario: str = "full"
    """Scenario name under configs/scenarios/ or a YAML path (full: the paper's task)."""
    curriculum: str = "none"
    """With stage: take that stage's scenario overrides from this curriculum (name or YAML path)."""
    stage: str = ""
    """A stage name of `curriculum` to evaluate on (on top of `scenario`); empty: the scenario itself."""
    overrides: dict[str, Any] = field(default_factory=dict)
    """Scenario overrides (configs/scenarios keys) on top of the checkpoint's and the stage's,
    e.g. overrides.robots.stop_distance=0.05 or overrides.lidar.noise_std=0.01."""
    backend: Literal["torch", "pymunk"] = "torch"
    """Simulator: torch (batched, kinematic) or pymunk (contact physics; CPU only, far slower: benchmarks/RESULTS.md)."""
    sim_to_sim: bool = False
    """Also run the same episodes (policy, seed) on the other backend; report.json then holds both
    backends' rates and the success gap under sim_to_sim."""
    protocol: Literal["independent", "paper"] = "independent"
    """independent: new goals every episode; paper: goals re-sampled every 5 episodes (the paper's test)."""
    out: str = ""
    """Directory for report.json, report.md and pictures (default: eval/<policy>-<scenario>-seed<seed>)."""
    num_envs: int = 0
    """Arenas run together; 0: the largest divisor of episodes up to 100."""
    sample: bool = False
    """Sample actions instead of taking the most probable bin."""
    plot_episodes: int = 3
    """Trajectory PNGs of the first episodes of arena 0."""
    gif_episodes: int = 1
    """Episodes of arena 0 animated into episode.gif (0: none)."""
    compile: Literal["auto", True, False] = "auto"
    """torch.compile the simulator: true, false or auto (sim.compile: compiled from 32 arenas on)."""
    progress_bar: bool = True
    """A tqdm bar over the episodes (on stderr)."""




def load_eval_config(args: list[str] | dict[str, Any]) -> EvalConfig:
    flat = parse_overrides(args) if isinstance(args, list) else dict(args)
    cfg = build(EvalConfig, nest(flat))
    if cfg.episodes < 1:
        raise ConfigError(f"episodes must be >= 1, got {cfg.episodes}")
    if cfg.num_envs < 0 or (cfg.num_envs and cfg.episodes % cfg.num_envs):
        raise ConfigError(f"num_envs must be 0 or divide episodes={cfg.episodes}, got {cfg.num_envs}")
    if cfg.policy == "checkpoint":
        if not cfg.checkpoint:
            raise ConfigError("policy=checkpoint needs checkpoint=PATH (or policy=orca|hl|hrvo|hungarian|greedy|random)")
        from mrta.train.checkpoint import load

        load(cfg.checkpoint)  # CheckpointError: missing, a directory, truncated, foreign, holding code
    if cfg.plot_episodes < 0 or cfg.gif_episodes < 0:
        raise ConfigError("plot_episodes and gif_episodes must be >= 0")
    if cfg.navground and cfg.policy not in BEHAVIORS:
        raise ConfigError(f"navground.* applies to policy=orca|hl|hrvo, not policy={cfg.policy}")
    navground_params(cfg)
    if cfg.policy in BEHAVIORS:
        require_extra("navground", "policy=orca|hl|hrvo", "baselines")
    if cfg.stage:
        stage_overrides(cfg)
    from mrta.envs import load_scenario

    load_scenario(cfg.scenario)  # the file's own values too, where the protocol or overrides replace them
    return cfg


def navground_params(cfg: EvalConfig) -> NavgroundParams:
    """The tuned parameters of ``cfg.policy``'s behaviour with ``cfg.navground`` on top."""
    base = to_dict(TUNED.get(cfg.policy, NavgroundParams()))
    return build(NavgroundParams, {**base, **cfg.navground}, "navground.")


def stage_overrides(cfg: EvalConfig) -> dict[str, Any]:
    """The scenario overrides of ``cfg.stage`` in ``cfg.curriculum`` (empty without a stage)."""
    if not cfg.stage:
        return {}
    if cfg.curriculum == "none":
        raise ConfigError(f"stage={cfg.stage} needs curriculum=NAME")
    from mrta.curriculum import load_curriculum

    stages = {s.name: s for s in load_curriculum(cfg.curriculum).stages}
    if cfg.stage not in stages:
        raise ConfigError(f"stage={cfg.stage}: curriculum {cfg.curriculum} has stages {list(stages)}")
    return dict(stages[cfg.stage].scenario)


def out_dir(cfg: EvalConfig) -> Path:
    where = Path(cfg.scenario).stem + (f"-{cfg.stage}" if cfg.stage else "")
    return Path(cfg.out or f"eval/{cfg.policy}-{where}-seed{cfg.seed}")


def arenas(cfg: EvalConfig) -> int:
    if cfg.num_envs:
        return cfg.num_envs
    return max(d for d in range(1, min(cfg.episodes, 100) + 1) if cfg.episodes % d == 0)


def build_run(cfg: EvalConfig, backend: str | None = None):
    """The environment on ``backend`` (default ``cfg.backend``) and the policy callable
    (validated: shapes match the checkpoint)."""
    from mrta.envs import MultiRobotEnv, load_scenario
    from mrta.eval.baselines import make_baseline
    from mrta.models import ObservationShapes

    overrides: dict[str, Any] = {}
    policy = None
    if cfg.policy == "checkpoint":
        from mrta.train.checkpoint import load_policy
        from mrta.train.config import deploy_overrides

        policy, train_cfg, shapes = load_policy(cfg.checkpoint)
        overrides = deploy_overrides(train_cfg) if cfg.deploy else dict(train_cfg.env.overrides)
    overrides = merge(overrides, stage_overrides(cfg))
    overrides = merge(overrides, cfg.overrides)
    overrides = merge(overrides, PROTOCOLS[cfg.protocol])
    overrides = merge(overrides, {"sim": {"compile": cfg.compile, "backend": backend or cfg.backend}})
    spec = load_scenario(cfg.scenario, **overrides)
    env = MultiRobotEnv(spec, num_envs=arenas(cfg))
    if cfg.policy in BEHAVIORS:
        from mrta.eval.navground import NavgroundPolicy

        policy = NavgroundPolicy(env, cfg.policy, info=cfg.info, quantize=cfg.quantize, params=navground_params(cfg))
    elif policy is None:
        policy = make_baseline(cfg.policy, spec, seed=cfg.seed)
    else:
        have = ObservationShapes.from_spec(env.observation_spec)
        if have != shapes:
            raise ConfigError(
                f"scenario={cfg.scenario} gives observations {to_dict(have)}, the checkpoint was trained on "
                f"{to_dict(shapes)}: use a scenario with the same robot/goal slots, lidar bins and history"
            )
    return env, policy


def layers(spec) -> dict[str, Any]:
    """The safety layers the episodes ran under (``robots.*`` keys; the shield's tracks only with
    the shield on)."""
    from mrta.deploy.runner import LAYER_KEYS

    r = spec.robots
    out = {k: getattr(r, k) for k in LAYER_KEYS if getattr(r, k) is not None}
    if r.mover_shield is not None:
        out["mover_shield_tracks"] = r.mover_shield_tracks
    return out


def _fmt(v: Any) -> str:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "-"
    if isinstance(v, float):
        return f"{v:.3f}"
    if isinstance(v, list):
        return "[" + ", ".join(_fmt(x) for x in v) + "]"
    return str(v)


SUMMARY_KEYS = ["episodes", "success_rate", "success_rate_ci95", "collision_rate", "timeout_rate",
                "timeout_stalled_rate", "timeout_driving_rate", "goal_rate", "makespan_mean", "makespan_std", "makespan_ci95",
                "allocation_optimality", "duplicate_goal_events", "path_efficiency", "linear_velocity_mean",
                "reverse_fraction", "mean_episode_seconds", "inference_ms_per_action", "host_cpu_steal"]
GAP_KEYS = ["success_rate", "success_rate_ci95", "collision_rate", "timeout_rate", "goal_rate", "makespan_mean"]
ROBOT_KEYS = ["robot", "control_hz", "linear_velocity_mean", "linear_velocity_std", "angular_velocity_mean",
              "angular_velocity_std", "collisions", "collision_time_mean", "collision_time_std", "goals_reached",
              "goal_time_mean", "goal_time_std"]


def markdown(report: dict[str, Any]) -> str:
    """The report as two markdown tables: the summary, and the paper's Table 2/3 per robot."""
    c = report["config"]
    where = f"scenario={c['scenario']}" + (f" stage={c['stage']} ({c['curriculum']})" if c["stage"] else "")
    how = f" info={c['info']} quantize={c['quantize']}" if c["policy"] in BEHAVIORS else ""
    extra = f" overrides={json.dumps(c['overrides'], sort_keys=True)}" if c.get("overrides") else ""
    extra += " layers=" + (json.dumps(report["layers"], sort_keys=True) if report.get("layers") else "none")
    lines = [f"# Evaluation: policy={c['policy']}{how} {where} protocol={c['protocol']} seed={c['seed']} "
             f"backend={c['backend']}{extra}", ""]
    lines += ["| metric | value |", "| --- | ---: |"]
    lines += [f"| {k} | {_fmt(report[k])} |" for k in SUMMARY_KEYS]
    lines += ["", "Collisions by what was hit (robots' first collisions; driving into it / struck standing or moving away):", ""]
    lines += ["| hit | driving_into | struck |", "| --- | ---: | ---: |"]
    lines += [f"| {k} | {v['driving_into']} | {v['struck']} |" for k, v in report["collisions_by_cause"].items()]
    sides = report["mover_strikes_by_bearing"]
    lines += ["", "Collisions with a moving obstacle by where it was, seen from the robot (front: within 45 degrees of "
              "its heading, side: 45 to 135, back: behind): " + ", ".join(f"{k} {v}" for k, v in sides.items())]
    lines += ["", "Per robot (the paper's Tables 2 and 3; velocities in m/s and rad/s, times in s):", ""]
    lines += ["| " + " | ".join(ROBOT_KEYS) + " |", "|" + " ---: |" * len(ROBOT_KEYS)]
    for row in report["per_robot"]:
        lines.append("| " + " | ".join(_fmt(row[k]) for k in ROBOT_KEYS) + " |")
    if "sim_to_sim" in report:
        gap = report["sim_to_sim"]
        lines += ["", f"Sim-to-sim (same policy and seeds): success gap torch - pymunk = {_fmt(gap['success_gap'])}", ""]
        lines += ["| backend | " + " | ".join(GAP_KEYS) + " |", "| --- |" + " ---: |" * len(GAP_KEYS)]
        for name in ("torch", "pymunk"):
            lines.append(f"| {name} | " + " | ".join(_fmt(gap[name][k]) for k in GAP_KEYS) + " |")
    return "\n".join(lines) + "\n"


def evaluate(cfg: EvalConfig) -> dict[str, Any]:
    """Run the episodes and write the report and pictures into ``out_dir(cfg)``."""
    from mrta.eval.metrics import episode_record, summarize
    from mrta.eval.pictures import plot_trajectories, write_gif
    from mrta.eval.runner import run_episodes

    out = out_dir(cfg)
    new_output("out", out, directory=True, empty=True)
    existed = out.exists()
    env, policy = build_run(cfg)
    steal = StealMeter()
    result = run_episodes(env, policy, episodes=cfg.episodes, seed=cfg.seed, sample=cfg.sample,
                          record_episodes=cfg.gif_episodes, progress=cfg.progress_bar)
    report = {"config": to_dict(cfg), **summarize(result.episodes, wall_seconds=result.wall_seconds, seed=cfg.seed)}
    report["layers"] = layers(env.spec)
    if cfg.policy in BEHAVIORS:
        report["navground_params"] = to_dict(navground_params(cfg))
    report["inference_ms_per_action"] = result.inference_ms_per_action
    report["wall_seconds"] = result.wall_seconds
    report["host_cpu_steal"] = steal.fraction()  # over the run: above 5%, its timings are a busy host's (mrta.host)
    if cfg.sim_to_sim:
        other = "pymunk" if cfg.backend == "torch" else "torch"
        env_other, policy_other = build_run(cfg, other)
        res = run_episodes(env_other, policy_other, episodes=cfg.episodes, seed=cfg.seed, sample=cfg.sample,
                           progress=cfg.progress_bar)
        env_other.close()
        rates = {cfg.backend: report, other: summarize(res.episodes, wall_seconds=res.wall_seconds, seed=cfg.seed)}
        report["sim_to_sim"] = {name: {k: rates[name][k] for k in GAP_KEYS} for name in ("torch", "pymunk")}
        report["sim_to_sim"]["success_gap"] = rates["torch"]["success_rate"] - rates["pymunk"]["success_rate"]
    with undone_on_failure(out, existed=existed):  # out was absent or empty
        out.mkdir(parents=True, exist_ok=True)
        backend_picture = env.backend_picture(0)  # arena 0 as the backend holds it at the end of the run
        if backend_picture is not None:
            backend_picture.figure.savefig(out / f"{cfg.backend}_space.png", dpi=100)
        first = [ep for ep in result.episodes if ep.arena == 0][: cfg.plot_episodes]
        report["pictures"] = [str(plot_trajectories(ep, ep.layout, out / f"trajectory_{k}.png").name) for k, ep in enumerate(first)]
        if result.frames:
            write_gif(result.frames, out / "episode.gif", seconds_per_frame=env.spec.episode.control_period)
            report["pictures"].append("episode.gif")
            report["gif_frames"] = len(result.frames)
            report["gif_episode_steps"] = [len(ep.commands) for ep in result.episodes if ep.arena == 0][: cfg.gif_episodes]
        (out / "report.md").write_text(markdown(report))
        tmp = out / "episodes.jsonl.tmp"
        tmp.write_text("".join(json.dumps(episode_record(ep)) + "\n" for ep in result.episodes))
        tmp.replace(out / "episodes.jsonl")
        tmp = out / "report.json.tmp"
        tmp.write_text(json.dumps(report, indent=2))
        tmp.replace(out / "report.json")
    env.close()
    return report


def main(argv: list[str] | None = None) -> int:
    args = cli_args(argv, __doc__)
    if args is None:
        return 0
    previous = signal.signal(signal.SIGTERM, sigterm_as_interrupt)
    cfg = None
    try:
        cfg = load_eval_config(args)
        report = evaluate(cfg)  # refuses an existing report before it builds anything
    except (ConfigError, FileExistsError, FileNotFoundError, ValueError) as e:
        print(f"eval: error: {e}", file=sys.stderr)
        return 2
    except OSError as e:  # disk full, read-only: report.json is written last, so none claims to be complete
        print(f"eval: error: could not write the report ({e.strerror or e}): no report.json written", file=sys.stderr)
        return 4
    except KeyboardInterrupt:
        if cfg is not None:
            for tmp in out_dir(cfg).glob("*.tmp"):
                tmp.unlink(missing_ok=True)
        print("eval: interrupted: no report.json written", file=sys.stderr)
        return 130
    finally:
        signal.signal(signal.SIGTERM, previous)
    return print_result(f"{markdown(report)}\nwritten to {out_dir(cfg)}")


if __name__ == "__main__":
    sys.exit(main())
