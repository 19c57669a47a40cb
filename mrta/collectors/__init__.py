"""Collector factory: one process or several, policy weights pushed after every update."""

from mrta.collectors.factory import EnvFactory, make_collector

__all__ = ["EnvFactory", "make_collector"]
