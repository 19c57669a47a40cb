"""The curriculum schema: an ordered list of stages, each a set of scenario overrides plus the
measured condition under which training moves on (ML-Agents' ``completion_criteria``).

``load_curriculum("default", base)`` reads ``configs/curriculum/default.yaml`` (or a path, or a
dict) and checks every stage against the environment's scenario ``base`` before anything
starts: unknown keys, an empty list, a threshold outside its measure's range, a stage that
needs more robots or obstacles than the environment has slots, or an arena too crowded to
spawn are a ``ConfigError`` naming the stage and the key.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from mrta.config import ConfigError, build, load_yaml

CURRICULUM_DIR = Path(__file__).resolve().parents[2] / "configs" / "curriculum"

Measure = Literal["success_rate", "goal_rate", "mean_reward", "collision_rate", "timeout_rate"]

HIGHER_IS_BETTER: dict[str, bool] = {
    "success_rate": True,
    "goal_rate": True,
    "mean_reward": True,
    "collision_rate": False,
    "timeout_rate": False,
}
"""Promotion needs ``measure >= threshold`` where higher is better, ``measure <= threshold`` otherwise."""

RATES = {"success_rate", "goal_rate", "collision_rate", "timeout_rate"}
"""Measures that are fractions of episodes, so their threshold must lie in [0, 1]."""


@dataclass(frozen=True)
class CompletionCriteria:
    measure: Measure
    """What is measured over the stage's own episodes (replayed and earlier-stage episodes excluded)."""
    threshold: float
    """Promote when the (smoothed) measure reaches this (>= for rates of good outcomes and reward, <= for collision/timeout rates)."""
    window: int = 200
    """Most recent episodes of the stage the measure averages over; it must be full before a promotion."""
    min_episodes: int = 0
    """Episodes of this stage before a promotion is allowed."""
    min_frames: int = 0
    """Environment steps of this stage before a promotion is allowed."""
    smoothing: float = 0.0
    """Exponential smoothing of the measure across batches: s = smoothing * s + (1 - smoothing) * window mean."""


@dataclass(frozen=True)
class Stage:
    name: str
    """Shown in logs, the progress bar and checkpoints."""
    scenario: dict[str, Any] = field(default_factory=dict)
    """Scenario overrides (configs/scenarios keys) on top of the training environment's scenario."""
    completion_criteria: CompletionCriteria | None = None
    """When to move on; the last stage has none."""
    max_frames: int | None = None
    """Move on after this many environment steps of the stage even if the criteria are not met."""
    replay: float = 0.0
    """Fraction of episodes drawn (uniformly) from the earlier stages, so they are not forgotten."""


@dataclass(frozen=True)
class Curriculum:
    stages: tuple[Stage, ...]
    """The stages, easiest first."""
    name: str = "curriculum"
    """Shown in logs."""

    def __len__(self) -> int:
        return len(self.stages)


def _label(i: int, name: object) -> str:
    """How an error names stage ``i``: its name as written, or quoted where it would break the
    one-line message (a newline, a control character)."""
    text = str(name)
    return f"curriculum stage {i} ({text if text.isprintable() else repr(text)})"


def load_curriculum(source: str | Path | dict[str, Any], base: Any = None) -> Curriculum:
    """A validated ``Curriculum`` from a name under ``configs/curriculum/``, a YAML path or a dict.

    With ``base`` (the training environment's ``ScenarioSpec``), each stage is also applied to a
    one-arena environment of that scenario and spawned once, so a stage that the environment
    cannot run fails here and not in a collector worker an hour later.
    """
    if isinstance(source, dict):
        data = source
    else:
        path = Path(source) if str(source).endswith((".yaml", ".yml")) else CURRICULUM_DIR / f"{source}.yaml"
        if not path.exists():
            known = sorted(p.stem for p in CURRICULUM_DIR.glob("*.yaml"))
            raise ConfigError(f"curriculum {str(source)!r}: no file {path} (shipped: {known})")
        data = load_yaml(path, "curriculum")
    if not isinstance(data, dict):
        raise ConfigError(f"curriculum must be a mapping with a 'stages' list, got {type(data).__name__}")
    if not data.get("stages"):
        raise ConfigError("curriculum.stages must be a non-empty list of stages")
    if not isinstance(data["stages"], list) or not all(isinstance(s, dict) for s in data["stages"]):
        raise ConfigError("curriculum.stages must be a list of mappings")
    stages = []
    for i, raw in enumerate(data["stages"]):
        label = _label(i, raw.get("name", "?"))
        try:
            stages.append(build(Stage, raw))
        except ConfigError as e:
            raise ConfigError(f"{label}: {e}") from None
    curriculum = Curriculum(stages=tuple(stages), name=str(data.get("name", "curriculum")))
    extra = sorted(set(data) - {"stages", "name"})
    if extra:
        raise ConfigError(f"curriculum: unknown key {extra[0]!r} (allowed: ['name', 'stages'])")
    _check(curriculum)
    if base is not None:
        _check_against(curriculum, base)
    return curriculum


def _check(curriculum: Curriculum) -> None:
    names = [s.name for s in curriculum.stages]
    last = len(names) - 1
    for i, st in enumerate(curriculum.stages):
        label = _label(i, st.name)

        def need(ok: bool, key: str, msg: str, label: str = label) -> None:
            if not ok:
                raise ConfigError(f"{label}: {key} {msg}")

        need(bool(st.name) and names.index(st.name) == i, "name", f"must be a non-empty name no earlier stage has, got {st.name!r}")
        need(0.0 <= st.replay < 1.0, "replay", f"must be in [0, 1), got {st.replay}")
        need(i > 0 or st.replay == 0.0, "replay", "must be 0 on the first stage (nothing to replay)")
        need(st.max_frames is None or st.max_frames >= 1, "max_frames", f"must be >= 1, got {st.max_frames}")
        c = st.completion_criteria
        if i == last:
            need(c is None and st.max_frames is None, "completion_criteria",
                 "must be absent on the last stage (there is nothing to promote to)")
            continue
        need(c is not None or st.max_frames is not None, "completion_criteria",
             "is missing: every stage but the last needs completion_criteria or max_frames")
        if c is None:
            continue
        key = "completion_criteria."
        if c.measure in RATES:
            need(0.0 <= c.threshold <= 1.0, key + "threshold", f"must be in [0, 1] for {c.measure}, got {c.threshold}")
        need(c.window >= 1, key + "window", f"must be >= 1, got {c.window}")
        need(c.min_episodes >= 0, key + "min_episodes", f"must be >= 0, got {c.min_episodes}")
        need(c.min_frames >= 0, key + "min_frames", f"must be >= 0, got {c.min_frames}")
        need(0.0 <= c.smoothing < 1.0, key + "smoothing", f"must be in [0, 1), got {c.smoothing}")


def slot_overrides(curriculum: Curriculum, base: Any) -> dict[str, dict[str, int]]:
    """Scenario overrides that give ``base`` (a ``ScenarioSpec``) the obstacle slots every stage
    of ``curriculum`` needs: the largest cylinder, rectangle and moving-obstacle counts of any
    stage, where they exceed the base's own slots; ``{}`` when it already has them.

    Robot and goal slots are left alone: they fix the observation, so a stage with more robots
    than ``robots.slots`` stays an error naming that key.
    """
    from mrta.envs.scenario import load_scenario

    need = {"circle_slots": base.circle_slots, "box_slots": base.box_slots, "moving": base.moving_slots}
    for i, st in enumerate(curriculum.stages):
        try:
            spec = load_scenario(base, **st.scenario)
        except ConfigError as e:
            raise ConfigError(f"curriculum stage {i} ({st.name}): scenario: {e}") from None
        need["circle_slots"] = max(need["circle_slots"], spec.static_obstacles.circles)
        need["box_slots"] = max(need["box_slots"], spec.static_obstacles.boxes)
        need["moving"] = max(need["moving"], spec.moving_obstacles.count)
    out: dict[str, dict[str, int]] = {}
    if need["circle_slots"] > base.circle_slots:
        out.setdefault("static_obstacles", {})["circle_slots"] = need["circle_slots"]
    if need["box_slots"] > base.box_slots:
        out.setdefault("static_obstacles", {})["box_slots"] = need["box_slots"]
    if need["moving"] > base.moving_slots:
        out["moving_obstacles"] = {"slots": need["moving"]}
    return out


def _check_against(curriculum: Curriculum, base: Any) -> None:
    """Apply every stage to a small environment of scenario ``base`` and spawn it."""
    from mrta.envs import MultiRobotEnv
    from mrta.envs.spawn import SpawnError

    env = MultiRobotEnv(base, num_envs=8)
    env.set_seed(0)
    for i, st in enumerate(curriculum.stages):
        label = _label(i, st.name)
        try:
            env.set_stage(st.scenario, i)
            env.reset()
        except ConfigError as e:
            raise ConfigError(f"{label}: scenario: {e}") from None
        except SpawnError as e:
            raise ConfigError(f"{label}: scenario: {e}") from None
