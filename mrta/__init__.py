"""mrta: one decentralized RL policy for multi-robot task allocation and navigation."""

__version__ = "0.1.0"
