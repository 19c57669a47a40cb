"""Promotion through the curriculum, decided from the episodes of each collected batch.

The scheduler only counts episodes and frames of the *current* stage: episodes that began
before a promotion, and replayed episodes of earlier stages, carry their own stage id and are
left out. It never touches an environment; ``stage_kwargs()`` is what the trainer sends to
every environment's ``set_stage`` (plain data, so it crosses process boundaries).
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass
from typing import Any

from mrta.curriculum.outcomes import EpisodeOutcomes
from mrta.curriculum.stages import HIGHER_IS_BETTER, Curriculum


@dataclass(frozen=True)
class Promotion:
    """A stage change: from ``old`` to ``new`` after ``frames`` environment steps of ``old``."""

    old: int
    new: int
    frames: int
    episodes: int
    measure: float | None
    """The (smoothed) measure when it happened; None for a promotion forced by max_frames."""
    forced: bool


class CurriculumScheduler:
    def __init__(self, curriculum: Curriculum) -> None:
        self.curriculum = curriculum
        self.stage = 0
        self._enter(0)
        self.history: list[dict[str, Any]] = []
        """Every promotion so far, with the run's frame counter when it happened."""

    def _enter(self, stage: int) -> None:
        self.stage = stage
        self.frames_in_stage = 0
        self.episodes_in_stage = 0
        crit = self.current.completion_criteria
        self.window: deque[float] = deque(maxlen=crit.window if crit else 1)
        self.smoothed: float | None = None

    @property
    def current(self):
        return self.curriculum.stages[self.stage]

    @property
    def final(self) -> bool:
        return self.stage == len(self.curriculum) - 1

    def stage_kwargs(self, stage: int | None = None) -> dict[str, Any]:
        """Keyword arguments of ``MultiRobotEnv.set_stage`` for the current stage (or ``stage``),
        with the earlier stages to replay."""
        stage = self.stage if stage is None else stage
        st = self.curriculum.stages[stage]
        earlier = {i: dict(s.scenario) for i, s in enumerate(self.curriculum.stages[:stage])}
        return {
            "stage": dict(st.scenario),
            "stage_id": stage,
            "replay": earlier if st.replay > 0 else {},
            "replay_fraction": st.replay,
        }

    def observe(self, outcomes: EpisodeOutcomes, frames: int, *, run_frames: int = 0) -> Promotion | None:
        """Take in one batch: its ended episodes and how many of its environment steps belong to
        the current stage. Returns the promotion it triggers, if any (at most one per batch)."""
        if self.final:
            return None
        mine = outcomes.select(outcomes.stage_id == self.stage)
        self.frames_in_stage += int(frames)
        self.episodes_in_stage += len(mine)
        st, crit = self.current, self.current.completion_criteria
        if crit is not None and len(mine):
            self.window.extend(mine.measure(crit.measure).tolist())
            value = sum(self.window) / len(self.window)
            self.smoothed = value if self.smoothed is None else crit.smoothing * self.smoothed + (1 - crit.smoothing) * value
        if crit is not None and self._met():
            return self._promote(False, run_frames)
        if st.max_frames is not None and self.frames_in_stage >= st.max_frames:
            return self._promote(True, run_frames)
        return None

    def _met(self) -> bool:
        crit = self.current.completion_criteria
        if self.smoothed is None or len(self.window) < crit.window:
            return False
        if self.episodes_in_stage < crit.min_episodes or self.frames_in_stage < crit.min_frames:
            return False
        if HIGHER_IS_BETTER[crit.measure]:
            return self.smoothed >= crit.threshold
        return self.smoothed <= crit.threshold

    def _promote(self, forced: bool, run_frames: int) -> Promotion:
        p = Promotion(self.stage, self.stage + 1, self.frames_in_stage, self.episodes_in_stage,
                      None if forced else self.smoothed, forced)
        self.history.append({**p.__dict__, "old_name": self.current.name, "run_frames": int(run_frames)})
        self._enter(self.stage + 1)
        return p

    # -- checkpoint state ----------------------------------------------------------------------
    def state_dict(self) -> dict[str, Any]:
        return {
            "stage": self.stage,
            "stage_name": self.current.name,
            "frames_in_stage": self.frames_in_stage,
            "episodes_in_stage": self.episodes_in_stage,
            "window": list(self.window),
            "smoothed": self.smoothed,
            "history": list(self.history),
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        stage = int(state["stage"])
        if not 0 <= stage < len(self.curriculum) or self.curriculum.stages[stage].name != state["stage_name"]:
            raise ValueError(
                f"checkpoint is at curriculum stage {stage} ({state['stage_name']!r}), which this curriculum "
                f"({[s.name for s in self.curriculum.stages]}) does not have at that position"
            )
        self._enter(stage)
        self.frames_in_stage = int(state["frames_in_stage"])
        self.episodes_in_stage = int(state["episodes_in_stage"])
        self.window.extend(float(x) for x in state["window"])
        self.smoothed = None if state["smoothed"] is None else float(state["smoothed"])
        self.history = list(state["history"])
