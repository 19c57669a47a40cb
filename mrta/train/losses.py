"""Loss modules by name: torchrl's PPO family, A2C (with a fix for composite actions), or any
``LossModule`` given as ``package.module:Class``.

The trainer sums every output key that starts with ``loss`` (torchrl's convention), so
swapping the loss needs no code change.
"""

from __future__ import annotations

import importlib
from typing import Any

import torch
from tensordict import TensorDictBase
from torchrl.objectives import A2CLoss, ClipPPOLoss, KLPENPPOLoss, LossModule, PPOLoss

from mrta.config import ConfigError


class CompositeA2CLoss(A2CLoss):
    """``A2CLoss`` for a policy with several action heads.

    torchrl 0.15's ``A2CLoss`` puts the (list-valued) action key into a set of in-keys and
    draws ``rsample`` for its entropy estimate; with a ``CompositeDistribution`` of
    categoricals both fail. Here the in-keys take each action key, and the entropy is the sum
    of the heads' exact entropies.
    """

    @property
    def in_keys(self) -> list:
        actions = self.tensor_keys.action
        keys = list(actions) if isinstance(actions, list) else [actions]
        keys += [("next", self.tensor_keys.reward), ("next", self.tensor_keys.done), ("next", self.tensor_keys.terminated)]
        keys += [*self.actor_network.in_keys, *[("next", k) for k in self.actor_network.in_keys]]
        if self.critic_coeff is not None:
            keys += self.critic_network.in_keys
        return list(dict.fromkeys(keys))

    def get_entropy_bonus(self, dist: torch.distributions.Distribution) -> torch.Tensor:
        entropy = dist.entropy()
        if isinstance(entropy, TensorDictBase):
            entropy = sum(entropy.values(True, True))
        return entropy.unsqueeze(-1)


AGENT_KEYS = {
    "value": ("agents", "state_value"),
    "advantage": ("agents", "advantage"),
    "value_target": ("agents", "value_target"),
    "reward": ("agents", "reward"),
    "done": ("agents", "done"),
    "terminated": ("agents", "terminated"),
}
"""Per-robot entries for the loss and GAE (``set_keys``): every robot has its own return."""

LOSSES: dict[str, type[LossModule]] = {
    "ClipPPOLoss": ClipPPOLoss,
    "KLPENPPOLoss": KLPENPPOLoss,
    "PPOLoss": PPOLoss,
    "A2CLoss": CompositeA2CLoss,
}


def loss_class(name: str) -> type[LossModule]:
    """The class for ``ppo.loss``: a name of ``LOSSES`` or ``package.module:Class``."""
    if name in LOSSES:
        return LOSSES[name]
    if ":" in name:
        module, _, attr = name.partition(":")
        try:
            cls = getattr(importlib.import_module(module), attr)
        except (ImportError, AttributeError) as e:
            raise ConfigError(f"ppo.loss: cannot import {name!r} ({e})") from None
        if not (isinstance(cls, type) and issubclass(cls, LossModule)):
            raise ConfigError(f"ppo.loss: {name!r} is not a torchrl LossModule")
        return cls
    raise ConfigError(f"ppo.loss: unknown loss {name!r} (known: {sorted(LOSSES)}, or 'package.module:Class')")


TORCHRL_ALIASES = {"critic_coef", "entropy_coef"}
"""The deprecated spellings torchrl's PPO and A2C losses still read from their ``**kwargs``."""


def loss_arguments(cls: type[LossModule]) -> set[str] | None:
    """The keyword arguments a loss class's constructors name, its parents' included; None when
    a constructor outside torchrl takes ``**kwargs`` (a user's loss may read any name)."""
    import inspect

    named = (inspect.Parameter.POSITIONAL_OR_KEYWORD, inspect.Parameter.KEYWORD_ONLY)
    names = set(TORCHRL_ALIASES)
    for klass in cls.__mro__:
        if not (issubclass(klass, LossModule) and "__init__" in vars(klass)):
            continue
        params = inspect.signature(klass.__init__).parameters
        if any(p.kind == inspect.Parameter.VAR_KEYWORD for p in params.values()) and not klass.__module__.startswith("torchrl."):
            return None
        names |= {n for n, p in params.items() if p.kind in named and n != "self"}
    return names


def check_loss_kwargs(cls: type[LossModule], loss_kwargs: dict[str, Any]) -> None:
    """``ConfigError`` for a ``ppo.loss_kwargs`` key the loss does not name: torchrl's losses take
    ``**kwargs`` and drop names they do not know, so a typo would change nothing silently."""
    accepted = loss_arguments(cls)
    if accepted is None:
        return
    unknown = sorted(set(loss_kwargs) - accepted)
    if unknown:
        raise ConfigError(f"unknown key ppo.loss_kwargs.{unknown[0]} for {cls.__name__} (its arguments: {sorted(accepted)})")


def make_loss(name: str, actor, critic, *, ppo: Any, value_head=None) -> LossModule:
    """The configured loss over the agent keys, with the PPO coefficients where they apply.

    ``value_head``: the critic without the shared trunk. The PPO losses run the actor, which
    writes the trunk's output into the batch, before the critic on the same batch, so the
    critic can read it instead of computing the trunk a second time (half the encoder work
    per gradient step, and the value gradient still reaches the trunk). Other losses get the
    full ``critic``.
    """
    cls = loss_class(name)
    if value_head is not None and issubclass(cls, PPOLoss):
        critic = value_head
    kwargs: dict[str, Any] = {"entropy_coeff": ppo.entropy_coeff, "critic_coeff": ppo.critic_coeff}
    if issubclass(cls, PPOLoss):
        kwargs["normalize_advantage"] = ppo.normalize_advantage
    if issubclass(cls, ClipPPOLoss):
        kwargs["clip_epsilon"] = ppo.clip_epsilon
    check_loss_kwargs(cls, ppo.loss_kwargs)
    kwargs.update(ppo.loss_kwargs)
    try:
        loss = cls(actor, critic, **kwargs)
    except TypeError as e:
        raise ConfigError(f"ppo.loss_kwargs: {cls.__name__} rejected its arguments ({e})") from None
    if issubclass(cls, A2CLoss):  # PPO losses read the action keys off the actor; A2C does not
        loss.set_keys(action=list(actor.dist_sample_keys))
    loss.set_keys(**AGENT_KEYS)
    return loss
