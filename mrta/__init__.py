"""mrta: one decentralized RL policy for multi-robot task allocation and navigation."""

__version__ = "0.1.0"


def _register_gymnasium() -> None:
    from mrta.envs.gym import register

    register()


_register_gymnasium()
