"""Collector factory: one process, several, or a Ray cluster; policy weights and curriculum stages pushed to them."""

from mrta.collectors.factory import BACKENDS, EnvFactory, batches, make_collector, push_stage

__all__ = ["BACKENDS", "EnvFactory", "batches", "make_collector", "push_stage"]
