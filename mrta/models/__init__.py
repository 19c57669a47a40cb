"""The policy: observation encoders, shared trunk, two categorical heads and the value head."""

from mrta.models.policy import (
    PRESETS,
    ModelConfig,
    ObservationShapes,
    count_parameters,
    make_actor_critic,
)

__all__ = ["ModelConfig", "ObservationShapes", "PRESETS", "count_parameters", "make_actor_critic"]
