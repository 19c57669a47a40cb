"""Collection on a Ray cluster: torchrl's ``RayCollector``, one remote ``Collector`` per actor.

Each actor rebuilds the environment from the picklable ``EnvFactory`` and steps it with its own
copy of the policy; the learner stays in the training process, which pushes new weights to
every actor after each update (``RayWeightSyncScheme``) and curriculum stages through
``map_fn`` (``push_stage``). Batches are synchronous: one ``[arenas, T]`` batch from every actor,
stacked, so a batch is the same whichever backend collected it.

Ray is optional (``pip install 'mrta[distributed]'``); nothing here imports it at module level.
Workers on other machines need ``mrta`` (this version) installed, or ``ray.runtime_env`` to ship it.
"""

from __future__ import annotations

import copy
import importlib.util
import math
import re
import socket
from collections.abc import Iterator
from dataclasses import dataclass, field, replace
from typing import Any

from tensordict import TensorDict

from mrta.config import ConfigError, first_line

ADDRESS = re.compile(r"^(auto|(ray://)?[A-Za-z0-9_.\-]+:\d{1,5})$")
"""What ``ray.address`` may be besides null: ``auto``, ``host:port`` or ``ray://host:port``."""
PROBE_TIMEOUT_S = 5.0
"""How long a ``host:port`` address may take to accept a TCP connection before it is refused."""


@dataclass(frozen=True)
class RayConfig:
    address: str | None = None
    """null: start a local Ray instance sized to the run (num_collectors x num_cpus CPUs), shut
    down when the run ends; ``auto``: join the cluster this machine is part of (``ray start``);
    ``host:port`` (the head's GCS) or ``ray://host:port`` (Ray Client): join that cluster."""
    num_collectors: int = 2
    """Remote collector actors; each steps ``env.num_envs`` arenas."""
    num_cpus: int = 1
    """CPUs Ray reserves for each collector, and its torch threads."""
    num_gpus: float = 0.0
    """GPUs Ray reserves for each collector (fractions share one); the collectors step on CPU."""
    runtime_env: dict[str, Any] = field(default_factory=dict)
    """Ray ``runtime_env`` for the workers, e.g. {pip: [mrta]} or {working_dir: .}; empty: the
    workers' Python must already have ``mrta`` installed."""


def ray_available() -> bool:
    return importlib.util.find_spec("ray") is not None


def check(cfg: RayConfig) -> None:
    """``ConfigError`` naming the ``ray.*`` key that is wrong."""
    if cfg.address is not None and not ADDRESS.match(cfg.address):
        raise ConfigError(f"ray.address: must be null, auto, host:port or ray://host:port, got {cfg.address!r}")
    if cfg.num_collectors < 1:
        raise ConfigError(f"ray.num_collectors: must be >= 1, got {cfg.num_collectors}")
    if cfg.num_cpus < 1:
        raise ConfigError(f"ray.num_cpus: must be >= 1, got {cfg.num_cpus}")
    if cfg.num_gpus < 0:
        raise ConfigError(f"ray.num_gpus: must be >= 0, got {cfg.num_gpus}")
    if not ray_available():
        raise ConfigError("collector.backend=ray: Ray is not installed (pip install 'mrta[distributed]')")


class RayUnavailable(ConfigError):
    """Ray could not be started or the cluster at ``ray.address`` could not be joined."""


class WorkerDied(RuntimeError):
    """A collector worker stopped in the middle of the run (its actor or process died)."""


def init_ray(cfg: RayConfig) -> bool:
    """Start or join Ray as ``cfg`` says; True if this call did (the caller then shuts it down),
    False if Ray was already initialised in this process. ``RayUnavailable`` (one line) if the
    cluster cannot be reached."""
    import ray

    if ray.is_initialized():
        return False
    kwargs: dict[str, Any] = {"include_dashboard": False, "runtime_env": cfg.runtime_env or None,
                              "configure_logging": True, "logging_level": "warning",
                              "log_to_driver": False}  # actor logs: /tmp/ray/session_latest/logs
    if cfg.address is None:
        kwargs.update(num_cpus=cfg.num_collectors * cfg.num_cpus,
                      num_gpus=math.ceil(cfg.num_collectors * cfg.num_gpus))
    else:
        kwargs["address"] = cfg.address
        if cfg.address != "auto":  # ray.init retries an address nobody answers at for minutes
            host, port = cfg.address.removeprefix("ray://").rsplit(":", 1)
            try:
                socket.create_connection((host, int(port)), timeout=PROBE_TIMEOUT_S).close()
            except OSError as e:
                raise RayUnavailable(f"ray.address: nothing answers at {cfg.address!r}: {e}") from None
    try:
        ray.init(**kwargs)
    except Exception as e:  # ConnectionError, ValueError, RuntimeError, grpc errors: all mean "not joined"
        first = first_line(e)
        where = "start a local Ray instance" if cfg.address is None else f"join the Ray cluster at {cfg.address!r}"
        raise RayUnavailable(f"ray.address: cannot {where}: {first}") from None
    return True


def make_ray_collector(env_factory, policy, cfg: RayConfig, *, frames_per_batch: int):
    """``cfg.num_collectors`` remote ``Collector`` actors, ``frames_per_batch`` environment steps
    per batch in all; Ray must be initialised (``init_ray``)."""
    from torchrl.collectors.distributed import RayCollector

    worker_factory = replace(env_factory, threads=cfg.num_cpus, device="cpu")
    if any(p.device.type != "cpu" for p in policy.parameters()):
        policy = copy.deepcopy(policy).to("cpu")  # what the actors unpickle must live on CPU
    remote = {"num_cpus": cfg.num_cpus, "num_gpus": cfg.num_gpus or None}
    collector = RayCollector(
        [worker_factory] * cfg.num_collectors,
        policy,
        frames_per_batch=frames_per_batch,
        total_frames=2**63 - 1,  # the trainer counts frames (RayCollector stops at -1)
        collector_class="single",
        collector_kwargs={"auto_register_policy_transforms": False},  # feed-forward policy: no InitTracker
        device="cpu",
        sync=True,
        remote_configs=remote,
    )
    collector.update_policy_weights_(TensorDict.from_module(policy).data)  # the sync scheme's first push
    return collector


def batches(collector) -> Iterator:
    """``collector``'s batches; an actor that died raises ``WorkerDied`` (one line) instead of
    Ray's multi-line error, so the run ends with a message rather than a traceback or a hang
    (``ray.wait`` returns as soon as a pending actor is gone)."""
    from ray.exceptions import RayActorError

    it = iter(collector)
    while True:
        try:
            data = next(it)
        except StopIteration:
            return
        except RayActorError as e:
            first = first_line(e)
            raise WorkerDied(f"a Ray collector actor died: {first}") from None
        yield data
