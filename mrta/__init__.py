"""mrta: one decentralized RL policy for multi-robot task allocation and navigation."""

__version__ = "0.1.0"

GYM_ENV_ID = "mrta/MultiRobotTaskNav-v0"
"""``gymnasium.make(GYM_ENV_ID, ...)`` builds ``mrta.envs.gym.MultiRobotGymEnv``."""


def _register_gymnasium() -> None:
    """Register the gymnasium id by its entry point: nothing heavy (torch) is imported here, so
    ``mrta.deploy`` runs on a robot with numpy and onnxruntime alone."""
    try:
        import gymnasium
    except ImportError:
        return
    if GYM_ENV_ID not in gymnasium.registry:
        gymnasium.register(id=GYM_ENV_ID, entry_point="mrta.envs.gym:MultiRobotGymEnv", disable_env_checker=False)


_register_gymnasium()
