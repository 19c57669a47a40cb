"""Collector factory: one process or several, policy weights and curriculum stages pushed to them."""

from mrta.collectors.factory import EnvFactory, make_collector, push_stage

__all__ = ["EnvFactory", "make_collector", "push_stage"]
