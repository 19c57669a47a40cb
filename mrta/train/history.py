"""The frame history stored once: an ``H``-frame observation without ``H`` copies of each frame.

With ``observation.history: H`` the environment's ``goals``, ``others`` and ``lidar`` hold the
last ``H`` frames of every step (newest first, the episode's first frame repeated before it).
Collected as they are, a rollout stores every frame ``H`` times, and again under ``next``. The
trainer instead steps its environments with ``history: 1``, which emit the same newest frame
(a frame and its derivatives do not depend on ``H``), and builds the stacked view only where a
network reads it:

- ``StackingPolicy``, at acting time, from a ring buffer of each arena's last ``H`` frames;
- ``FrameHistory``, in the learner, for the agent-steps of one minibatch (or the episode ends
  the critic bootstraps from), by gathering frames ``t, t-1, ..., t-H+1`` of the same episode
  from the batch and from the tail of the batches before it.

Both give exactly the environment's stacked observation (tests/test_history.py). An episode's
first frame is the one whose clock reads 0: ``time`` is 0 only at a reset.
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torch import Tensor, nn

from mrta.models.policy import OBS

HISTORY_KEYS = ("goals", "others", "lidar")
"""Observation entries with a frame axis (the first axis after the ``[..., robots]`` batch)."""


def episode_age(time: Tensor, dt: float) -> Tensor:
    """Steps since each arena's episode started, from the observation's ``time`` ``[..., R, 1]``
    (seconds, 0 for robot slots out of the episode): ``[...]``, 0 on an episode's first step."""
    return torch.round(time.amax(dim=(-2, -1)) / dt).long()


class StackingPolicy(TensorDictModuleBase):
    """``module`` (the actor-critic of ``H``-frame observations) acting on an environment that
    emits single frames: keeps the last ``H`` frames of every arena and hands ``module`` the
    stacked view, which never enters the tensordict (so the collector stores one frame).

    Called once per environment step on ``[arenas]`` tensordicts, as a collector calls its
    policy; an arena whose clock reads 0 starts its history from that frame, as the
    environment does. A call with another batch shape starts every history anew.
    """

    def __init__(self, module: TensorDictModuleBase, history: int, dt: float) -> None:
        super().__init__()
        self.module, self.H, self.dt = module, history, dt
        self.in_keys, self.out_keys = list(module.in_keys), list(module.out_keys)
        self._frames: dict[str, Tensor] = {}

    def reset_history(self) -> None:
        self._frames = {}

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        obs = tensordict.get(OBS)
        axis = obs.batch_dims  # the frame axis of every history entry
        start = episode_age(obs.get("time"), self.dt) == 0  # [*arenas]
        stacked = {}
        for key in HISTORY_KEYS:
            new = obs.get(key)
            if new.shape[axis] != 1:
                raise ValueError(f"StackingPolicy expects single frames; {key} has {new.shape[axis]} (axis {axis})")
            full = new.expand(*new.shape[:axis], self.H, *new.shape[axis + 1 :])
            old = self._frames.get(key)
            if old is None or old.shape != full.shape:
                stacked[key] = full.clone()
            else:
                shifted = torch.cat((new, old.narrow(axis, 0, self.H - 1)), dim=axis)
                first = start.view(*start.shape, *([1] * (full.ndim - start.ndim)))
                stacked[key] = torch.where(first, full, shifted)
        self._frames = stacked
        view = tensordict.copy()  # shallow: the stacked entries stay out of ``tensordict``
        view.set(OBS, obs.copy().update(stacked))
        out = self.module(view)
        for key in self.out_keys:
            tensordict.set(key, out.get(key))
        return tensordict


class FrameHistory:
    """The learner's side: stacked observations of chosen agent-steps of a ``[arenas, T]``
    batch of single frames. ``extend(batch)`` once per batch, in collection order (the tail of
    the previous batches supplies the frames before ``t = 0``), then ``stack`` / ``stack_next``.
    """

    def __init__(self, history: int, dt: float) -> None:
        self.H, self.dt = history, dt
        self._tail: dict[str, Tensor] | None = None
        self._last: tuple[Tensor, Tensor] | None = None
        """The previous batch's final next lidar frame and done flag (``[N, R, ...]``, ``[N]``)."""
        self._frames: dict[str, Tensor] = {}
        self._age: Tensor | None = None

    def extend(self, batch: TensorDictBase) -> None:
        """Take the frames of ``batch`` (``[arenas, T]``, the same arenas as the batch before)."""
        P = self.H - 1
        obs = batch.get(OBS)
        age = episode_age(obs.get("time"), self.dt)  # [N, T]
        frames = {key: obs.get(key) for key in HISTORY_KEYS}  # [N, T, R, 1, ...]
        tail = self._tail
        if tail is None or any(tail[k].shape[0] != v.shape[0] or tail[k].shape[2:] != v.shape[2:] for k, v in frames.items()):
            steps = torch.arange(age.shape[1], device=age.device)
            if (age > steps).any():
                raise ValueError("FrameHistory: the first batch must start where every episode starts (time 0)")
            tail = {k: v.new_zeros(v.shape[0], P, *v.shape[2:]) for k, v in frames.items()}
        elif self._last is not None:
            # an arena that did not reset continues where it stopped: batches arrive in order,
            # arenas in the same rows (else the stacks would mix arenas: refuse)
            lidar, done = self._last
            same = (frames["lidar"][:, 0] == lidar).flatten(1).all(-1) | done
            if not same.all():
                raise ValueError(f"FrameHistory: batch does not continue the previous one in arenas "
                                 f"{same.logical_not().nonzero().flatten().tolist()[:5]}")
        self._frames = {k: torch.cat((tail[k], frames[k]), dim=1) for k in HISTORY_KEYS}
        self._tail = {k: v[:, v.shape[1] - P :] for k, v in self._frames.items()}
        self._age = age.clamp_max(P)
        self._last = (batch.get("next").get(OBS).get("lidar")[:, -1], batch.get(("next", "done"))[:, -1].flatten(1).any(-1))

    def _gather(self, arena: Tensor, step: Tensor, robot: Tensor | None, lags: Tensor) -> dict[str, Tensor]:
        """Frames ``step - min(lag, age)`` of each position, for each lag (``[m, len(lags), ...]``,
        or ``[m, R, len(lags), ...]`` with ``robot=None``)."""
        P = self.H - 1
        back = torch.minimum(lags.view(1, -1), self._age[arena, step].view(-1, 1))
        src = P + step.view(-1, 1) - back  # [m, lags] into the tail + batch frames
        a = arena.view(-1, 1)
        if robot is not None:
            r = robot.view(-1, 1)
            return {k: v[a, src, r].squeeze(2) for k, v in self._frames.items()}
        return {k: v[a, src].squeeze(3).transpose(1, 2) for k, v in self._frames.items()}

    def stack(self, arena: Tensor, step: Tensor, robot: Tensor | None = None) -> dict[str, Tensor]:
        """The ``H``-frame observation entries of the agent-steps ``(arena, step, robot)``:
        ``[m, H, ...]``; with ``robot=None`` every robot's, ``[m, R, H, ...]``."""
        return self._gather(arena, step, robot, torch.arange(self.H, device=arena.device))

    def stack_next(self, arena: Tensor, step: Tensor, newest: TensorDictBase) -> dict[str, Tensor]:
        """The ``H``-frame *next* observation of every robot at ``(arena, step)``, whose newest
        frames are ``newest`` (the ``next`` observation entries there, ``[m, R]``): the frame
        after ``step`` followed by the ``H - 1`` newest of ``step``'s own stack."""
        older = self._gather(arena, step, None, torch.arange(self.H - 1, device=arena.device))
        return {k: torch.cat((newest.get(k), older[k]), dim=2) for k in HISTORY_KEYS}


def stacked_policy(model: nn.Module, history: int, dt: float) -> nn.Module:
    """What a collector of single-frame environments runs: ``model`` itself for one frame, else
    ``model`` behind a ``StackingPolicy``."""
    return model if history == 1 else StackingPolicy(model, history, dt)
