"""The tensordict keys the model reads and writes (one definition for the policy, its recurrent
core and the trainer)."""

OBS = ("agents", "observation")
"""The per-robot observation entries (``goals``, ``others``, ``lidar``, ``time``, masks)."""
HIDDEN = ("agents", "hidden")
"""The shared trunk's output."""
MEMORY = ("agents", "memory")
"""The recurrent core's output (``model.memory: gru | lstm``): what the heads then read."""
STATE = ("agents", "recurrent_state")
"""``[..., R, S, 1, width]`` the recurrent state a step started from (S = 1 for a GRU, 2 for an
LSTM: h, c)."""
NEXT_STATE = ("agents", "next_recurrent_state")
"""The recurrent state after the step: where the next observation's value starts from."""
IS_INIT = ("agents", "is_init")
"""``[..., R, 1]`` the step starts an episode (its recurrent state is zero)."""
TIME = (*OBS, "time")
"""Seconds since the episode started: 0 only on an episode's first step."""
TEAM = ("agents", "team")
"""``model.critic: centralized``: the mean trunk output of a robot's teammates in the episode,
which the value head reads with the robot's own (stored with the rollout, so the learner's
value head reads it as collected)."""
SLOT_ACTIVE = ("agents", "slot_active")
"""``[..., R, 1]`` the robot takes part in the episode."""
