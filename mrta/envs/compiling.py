"""``sim.compile``: the simulator's pure kernels under ``torch.compile``, eager, or compiled with
a fall-back to eager (``auto``)."""

from __future__ import annotations

import os
import warnings

import torch

from mrta.config import first_line

AUTO_COMPILE_MIN_ENVS = 32
"""``sim.compile: auto`` compiles from this many arenas on (benchmarks/RESULTS.md)."""


def compile_mode(setting: bool | str, num_envs: int) -> bool | str:
    """``sim.compile`` resolved for a world of ``num_envs`` arenas: ``True``, ``False`` or
    ``"auto"`` (compile, falling back to eager where compiling fails)."""
    if setting != "auto":
        return bool(setting)
    if os.environ.get("MRTA_SIM_COMPILE", "1") == "0" or num_envs < AUTO_COMPILE_MIN_ENVS:
        return False
    return "auto"


RECOMPILE_LIMIT = 64
"""Graphs dynamo keeps per kernel while the simulator calls it. A kernel compiles once per slot
occupancy (``used_slots``: a curriculum stage each) and per call shape (full batch, reset
subsets), more than dynamo's default of 8, past which it would run the kernel eagerly."""


def compiled(fn, mode: bool | str, **options):
    """``fn`` under ``torch.compile(**options)`` (``True``), as it is (``False``), or, for
    ``"auto"``, compiled with a fall-back to ``fn`` if compiling fails. The compiled calls run
    with dynamo's recompile limit at ``RECOMPILE_LIMIT`` (restored after each call)."""
    if mode is False:
        return fn
    if mode is True:
        return _Compiled(torch.compile(fn, **options))
    return _CompiledOrEager(fn, _Compiled(torch.compile(fn, **options)))


class _Compiled:
    """A compiled function called with the recompile limit raised to ``RECOMPILE_LIMIT`` for the
    call only (a plain attribute set and restore: cheaper than ``config.patch`` per call).
    The limit is dynamo's process-wide setting: threads calling kernels at once would see each
    other's; an environment steps its kernels from one thread."""

    def __init__(self, compiled_fn) -> None:
        self.compiled_fn = compiled_fn

    def __call__(self, *args, **kwargs):
        config = torch._dynamo.config
        old = config.recompile_limit
        config.recompile_limit = max(old, RECOMPILE_LIMIT)
        try:
            return self.compiled_fn(*args, **kwargs)
        finally:
            config.recompile_limit = old


class _CompiledOrEager:
    """Calls the compiled function; if compiling fails (no C++ compiler, an unsupported
    platform), warns once and calls the eager one from then on. An error of the function itself
    is raised again by the eager call."""

    def __init__(self, fn, compiled_fn) -> None:
        self.fn, self.compiled_fn = fn, compiled_fn

    def __call__(self, *args, **kwargs):
        if self.compiled_fn is not None:
            try:
                return self.compiled_fn(*args, **kwargs)
            except Exception as e:  # noqa: BLE001 - inductor and dynamo raise many types
                first = first_line(e)
                warnings.warn(f"sim.compile=auto: torch.compile of {self.fn.__name__} failed "
                              f"({type(e).__name__}: {first[:200]}); running it eagerly", RuntimeWarning, stacklevel=2)
                self.compiled_fn = None
        return self.fn(*args, **kwargs)
