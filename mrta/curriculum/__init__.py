"""Curriculum learning: YAML stages (``stages``), episode outcomes (``outcomes``), promotion (``scheduler``)."""

from mrta.curriculum.outcomes import EpisodeOutcomes
from mrta.curriculum.scheduler import CurriculumScheduler, Promotion
from mrta.curriculum.stages import (
           CompletionCriteria,
           Curriculum,
           Stage,
           load_curriculum,
           slot_overrides,
)

__all__ = ["CompletionCriteria", "Curriculum", "CurriculumScheduler", "EpisodeOutcomes", "Promotion", "Stage", "load_curriculum",
           "slot_overrides"]
