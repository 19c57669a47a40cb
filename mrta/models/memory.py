"""A recurrent core between the shared trunk and the heads (``model.memory: gru | lstm``).

torchrl's ``GRUModule`` / ``LSTMModule`` over the trunk's output: the heads read its output
``("agents", "memory")`` instead of the trunk's. Each robot carries its own state; it starts
at zero where an episode starts (the observation's clock reads 0 there, as for the frame
history).

- **Acting** (``forward``: collection, evaluation; one call per environment step): the core
  keeps each robot's state between calls (a call with another batch shape starts anew) and
  writes into the tensordict the state the step started from, the state after it, and
  ``is_init``: what the learner needs, at ``layers x width`` floats per robot and step.
- **Learning** (``sequence``): the rollout's steps of one robot as a sequence ``[k, T]``; the
  GRU runs over it from the stored state at the first step (torchrl's recurrent mode, which
  restarts at every ``is_init``), so the gradient flows through time within the batch, as in
  torchrl's and CleanRL's recurrent PPO.
- **One step from a given state** (``step``): the critic's bootstrap values at episode ends.
"""

from __future__ import annotations

from typing import Literal

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torch import Tensor, nn
from torchrl.modules import GRUModule, LSTMModule, set_recurrent_mode

from mrta.models.keys import HIDDEN, IS_INIT, MEMORY, NEXT_STATE, STATE, TIME

Memory = Literal["none", "gru", "lstm"]


def cell_step(rnn: nn.GRU | nn.LSTM, x: Tensor, state: Tensor) -> tuple[Tensor, Tensor]:
    """One step of ``rnn`` without resets or tensordicts: ``x`` ``[n, F]``, ``state``
    ``[n, S, 1, width]`` -> output ``[n, width]`` and the next state (``RecurrentCore.step``'s
    arithmetic, for an exported actor)."""
    h0 = state[:, 0].transpose(0, 1)  # [layers, n, width]
    if isinstance(rnn, nn.GRU):
        y, h = rnn(x.unsqueeze(1), h0)
        return y.squeeze(1), h.transpose(0, 1).unsqueeze(1)
    y, (h, c) = rnn(x.unsqueeze(1), (h0, state[:, 1].transpose(0, 1)))
    return y.squeeze(1), torch.stack((h.transpose(0, 1), c.transpose(0, 1)), dim=1)


class RecurrentCore(TensorDictModuleBase):
    """A one-layer GRU or LSTM of ``width`` units over ``in_features`` trunk features."""

    in_keys = [HIDDEN, TIME]
    out_keys = [MEMORY, STATE, NEXT_STATE, IS_INIT]

    def __init__(self, kind: Literal["gru", "lstm"], in_features: int, width: int) -> None:
        super().__init__()
        if kind not in ("gru", "lstm"):
            raise ValueError(f"memory must be gru or lstm, not {kind!r}")
        self.kind, self.width = kind, width
        self.state_names = ["h"] if kind == "gru" else ["h", "c"]
        cls = GRUModule if kind == "gru" else LSTMModule
        # "scan": sequences restart at is_init inside the step loop, without torchrl's default
        # split-and-pad of every trajectory (the same outputs; benchmarks/RESULTS.md)
        self.rnn = cls(
            input_size=in_features, hidden_size=width, recurrent_backend="scan",
            in_keys=["x", *self.state_names], out_keys=["y", *[("next", n) for n in self.state_names]],
        )
        self._state: Tensor | None = None

    def zero_state(self, batch: torch.Size, like: Tensor) -> Tensor:
        return like.new_zeros(*batch, len(self.state_names), 1, self.width)

    def _inputs(self, x: Tensor, state: Tensor, is_init: Tensor) -> TensorDict:
        td = TensorDict({"x": x, "is_init": is_init.unsqueeze(-1)}, batch_size=x.shape[:-1])
        for i, name in enumerate(self.state_names):
            td.set(name, state[..., i, :, :])
        return td

    def step(self, x: Tensor, state: Tensor, is_init: Tensor) -> tuple[Tensor, Tensor]:
        """One step from ``state`` (``[..., S, 1, width]``; zero where ``is_init``): output
        ``[..., width]`` and the next state."""
        td = self.rnn(self._inputs(x, state, is_init))
        return td.get("y"), torch.stack([td.get(("next", n)) for n in self.state_names], dim=-3)

    @property
    def torch_rnn(self) -> nn.GRU | nn.LSTM:
        """The ``torch.nn.GRU`` / ``LSTM`` inside torchrl's module (what an exported actor holds)."""
        return self.rnn.gru if self.kind == "gru" else self.rnn.lstm

    def sequence(self, x: Tensor, state: Tensor, is_init: Tensor) -> Tensor:
        """Outputs ``[k, T, width]`` of ``k`` sequences ``x`` ``[k, T, F]``, each starting from
        its stored ``state`` ``[k, T, S, 1, width]`` at ``t = 0`` and at every ``is_init`` step."""
        with set_recurrent_mode(True):
            return self.rnn(self._inputs(x, state, is_init)).get("y")

    def reset_state(self) -> None:
        self._state = None

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        x = tensordict.get(HIDDEN)  # [*B, R, F]
        batch = x.shape[:-1]
        start = tensordict.get(TIME).amax(dim=(-2, -1)) == 0  # [*B]: the arena's episode starts
        is_init = start.unsqueeze(-1).expand(batch)
        state = self._state
        if state is None or state.shape[:-3] != batch:
            state = self.zero_state(batch, x)
        state = torch.where(is_init[..., None, None, None], 0.0, state)
        y, nxt = self.step(x, state, is_init)
        self._state = nxt.detach()
        tensordict.set(MEMORY, y)
        tensordict.set(STATE, state)
        tensordict.set(NEXT_STATE, nxt.detach())
        tensordict.set(IS_INIT, is_init.unsqueeze(-1))
        return tensordict
