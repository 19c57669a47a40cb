"""The shared-trunk actor-critic of paper section 3.3, as TorchRL modules.

One network for every robot (parameter sharing): encoders for each observation part, a ReLU
trunk shared by both heads, a tanh policy head with two 17-way categorical outputs (linear and
angular velocity) and a tanh value head with a linear output.

- lidar: 1-D convolutions over the beams with *circular* padding (beam 359 neighbours beam 0),
  history frames and the reading/derivative pair as input channels;
- goals, other robots: masked and flattened into linear layers (the goal slots keep their
  identity, which the policy needs to drive to one of them), or (``goals="set"``) one token
  per goal, the robot's own and each teammate's features of it, through a permutation-
  invariant set encoder (``GoalSet``);
- tracked moving obstacles (``observation.movers``): their scaled centres and velocities,
  masked and flattened into a linear layer;
- time: one scaled scalar.

Masked goals and robots are multiplied by zero *inside* the model, so whatever the
environment leaves in those slots cannot change the output.

The model knows the observation only through its shapes (``ObservationShapes``); it reads
nothing of the simulator.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, replace
from typing import Literal, get_args

import torch
from tensordict.nn import CompositeDistribution, TensorDictModule, TensorDictSequential
from torch import Tensor, nn
from torchrl.modules import ActorValueOperator, ProbabilisticActor, ValueOperator

from mrta.models.keys import HIDDEN, MEMORY, OBS, SLOT_ACTIVE, TEAM
from mrta.models.memory import Memory, RecurrentCore

__all__ = ["HIDDEN", "OBS"]  # re-exported: the keys' home is mrta.models.keys
ACTION_NAMES = ("linear", "angular")


@dataclass(frozen=True)
class ObservationShapes:
    """Per-agent observation sizes, as the environment's spec gives them."""

    history: int
    """Frames H."""
    goals: int
    """Goal slots G."""
    robots: int
    """Robot slots R (the model sees R - 1 others)."""
    lidar_bins: int
    """Lidar readings per frame."""
    claimed_flags: bool
    """Whether ``goal_claimed`` is part of the observation."""
    action_bins: int = 17
    """Categories of each action head."""
    movers: int = 0
    """Tracked moving obstacles K in the observation (``movers`` ``[K, 4]``); 0: none."""
    assignment: bool = False
    """Whether ``goal_assigned`` (``[G]``, the team matching's goal of this robot) is part of the observation."""

    @classmethod
    def from_spec(cls, spec) -> ObservationShapes:
        """Sizes from an env's ``observation_spec`` (a ``Composite`` with the ``OBS`` entries)."""
        obs = spec[OBS]
        H, _, G = obs["goals"].shape[-3:]
        return cls(
            history=H,
            goals=G,
            robots=obs["others"].shape[-3] + 1,
            lidar_bins=obs["lidar"].shape[-1],
            claimed_flags="goal_claimed" in obs.keys(),
            movers=obs["movers"].shape[-2] if "movers" in obs.keys() else 0,
            assignment="goal_assigned" in obs.keys(),
        )


@dataclass(frozen=True)
class ModelConfig:
    lidar_channels: tuple[int, ...] = (16, 32)
    """Output channels of each circular Conv1d over the beams (each halves the length)."""
    lidar_kernel: int = 5
    """Convolution kernel size (odd)."""
    lidar_pool: int = 4
    """Adaptive max-pool of the last conv map to this length before the linear layer (0: none)."""
    lidar_embed: int = 128
    """Lidar embedding width."""
    lidar_channels_last: bool = True
    """Run the lidar convolutions channels-last in float32 CPU passes (``LidarConv1d``): faster
    with few input channels and a pooling after them (this preset), slower where a long history
    makes the input wide (the paper preset; benchmarks/RESULTS.md). The same function either way."""
    goal_embed: int = 64
    """Embedding width of the robot's own goal features."""
    others_embed: int = 64
    """Embedding width of the other robots' goal features."""
    trunk: tuple[int, ...] = (256, 256)
    """Shared ReLU layers."""
    policy_hidden: tuple[int, ...] = (128,)
    """tanh layers of the policy head."""
    value_hidden: tuple[int, ...] = (128,)
    """tanh layers of the value head."""
    distance_scale: float = 0.2
    """Goal distances are multiplied by this (1 / arena size)."""
    rate_scale: float = 1.0 / 1.82
    """Goal distance and bearing rates are multiplied by this (1 / max turn rate)."""
    lidar_scale: float = 1.0 / 3.5
    """Lidar readings are multiplied by this (1 / max range)."""
    lidar_rate_scale: float = 0.1 / 3.5
    """Lidar rates are multiplied by this (per-step change in range units)."""
    time_scale: float = 1.0 / 120.0
    """Elapsed time is multiplied by this (1 / T_max)."""
    movers_embed: int = 32
    """Embedding width of the tracked moving obstacles (used where the observation has them)."""
    mover_position_scale: float = 1.0 / 3.5
    """Tracked mover centres are multiplied by this (1 / lidar range)."""
    mover_velocity_scale: float = 1.0 / 0.26
    """Tracked mover velocities are multiplied by this (1 / the robot's top speed)."""


PRESETS: dict[str, ModelConfig] = {
    # small and fast: what trains on a 2-core CPU
    "default": ModelConfig(),
    # 1,179,569 parameters with the paper's 75-frame observation (the paper: 1,179,347)
    "paper": ModelConfig(
        lidar_channels=(32, 32),
        lidar_kernel=5,
        lidar_pool=0,
        lidar_embed=206,
        lidar_channels_last=False,
        goal_embed=128,
        others_embed=64,
        trunk=(256,),
        policy_hidden=(128,),
        value_hidden=(128,),
    ),
}


def _mlp(sizes: list[int], act: type[nn.Module], last_act: bool = True) -> nn.Sequential:
    layers: list[nn.Module] = []
    for i, (a, b) in enumerate(zip(sizes[:-1], sizes[1:], strict=True)):
        layers.append(nn.Linear(a, b))
        if last_act or i < len(sizes) - 2:
            layers.append(act())
    return nn.Sequential(*layers)


class WindowMaxPool1d(nn.Module):
    """``nn.AdaptiveMaxPool1d(n_out)`` for a fixed input length, as explicit windows: the same
    output and gradient, exportable to ONNX (which has no adaptive pooling), and a faster
    forward pass than torch's adaptive kernel on CPU; its backward (one ``amax`` gradient per
    window) is slower than torch's, hence ``LidarMaxPool``."""

    def __init__(self, n_in: int, n_out: int) -> None:
        super().__init__()
        # torch's adaptive windows: [floor(i * n_in / n_out), ceil((i + 1) * n_in / n_out))
        self.windows = [((i * n_in) // n_out, -((-(i + 1) * n_in) // n_out)) for i in range(n_out)]

    def forward(self, x: Tensor) -> Tensor:
        return torch.stack([x[..., a:b].amax(-1) for a, b in self.windows], dim=-1)


class LidarMaxPool(nn.AdaptiveMaxPool1d):
    """Adaptive max pooling computed the faster way for the pass at hand: ``WindowMaxPool1d``
    when no gradient is needed (collection, evaluation: the same values), torch's kernel when
    one is (its backward scatters the stored argmax indices)."""

    def __init__(self, n_in: int, n_out: int) -> None:
        super().__init__(n_out)
        self.windows = WindowMaxPool1d(n_in, n_out)

    def forward(self, x: Tensor) -> Tensor:
        if torch.is_grad_enabled() and x.requires_grad:
            return super().forward(x)
        return self.windows(x)


class LidarConv1d(nn.Conv1d):
    """``nn.Conv1d`` (the same parameters and state dict) whose float32 CPU passes can run as a
    channels-last 2-D convolution (``[N, C, 1, L]``). For the default encoder's shapes (2 and 16
    input channels, tens of beams, thousands of samples) oneDNN's channels-last kernels are
    faster than its 1-D ones, in the backward pass most, and the ReLU and max pooling after them
    read the channels-last output faster too (benchmarks/RESULTS.md). The output is the same
    function up to float32 rounding, a ``[N, O, L_out]`` tensor with channels-last strides that
    the next such layer reads without a copy. Other passes (autocast, CUDA, padding) are
    ``nn.Conv1d``'s own; ``Encoder.for_inference`` (export) keeps plain ``nn.Conv1d`` layers."""

    channels_last: bool = True
    """Take the channels-last path where it applies (False: always ``nn.Conv1d``'s)."""

    def forward(self, x: Tensor) -> Tensor:
        if (self.channels_last and x.device.type == "cpu" and x.dtype == torch.float32 and self.padding == (0,)
                and not torch.is_autocast_enabled("cpu")):
            x2 = x.unsqueeze(2).contiguous(memory_format=torch.channels_last)
            w2 = self.weight.unsqueeze(2).contiguous(memory_format=torch.channels_last)
            return nn.functional.conv2d(x2, w2, self.bias, (1, self.stride[0]), 0, (1, self.dilation[0]), self.groups).squeeze(2)
        return super().forward(x)


def wrap_pad(x: Tensor, pad: int) -> Tensor:
    """Circular padding of the last dimension, as one concatenation (ONNX ``Concat``; torch's
    ``padding_mode="circular"`` exports as ``Pad(mode="wrap")``, which ONNX Runtime runs slower
    and OpenVINO cannot read)."""
    return torch.cat((x[..., -pad:], x, x[..., :pad]), dim=-1) if pad else x


class WrapPad(nn.Module):
    """``wrap_pad`` as a layer (``Encoder.for_inference`` when the layers pad one by one)."""

    def __init__(self, pad: int) -> None:
        super().__init__()
        self.pad = pad

    def forward(self, x: Tensor) -> Tensor:
        return wrap_pad(x, self.pad)


def _scaled(x: Tensor, scale: Tensor | None) -> Tensor:
    return x if scale is None else x * scale


GoalEncoding = Literal["flat", "set"]


class GoalSet(nn.Module):
    """Goal tokens ``[*, G, features]`` (valid where ``[*, G]``) to one ``out`` vector, the same
    for any order of the goal slots (DeepSets with attention pooling): a ReLU embedding of
    each token, a ReLU layer over each token next to the max over all tokens (so a goal is
    seen against the others), then the softmax-weighted sum of the tokens (a learned score per
    token: which goal the robot weighs) beside their max, through a ReLU layer. A learned null
    token is always present, so a robot with no valid goal still has one; invalid goals get no
    weight and take no part in the maxima."""

    def __init__(self, features: int, width: int, out: int) -> None:
        super().__init__()
        self.embed = nn.Linear(features, width)
        self.null = nn.Parameter(torch.zeros(1, 1, width))
        self.mix = nn.Linear(2 * width, width)
        self.score = nn.Linear(width, 1)
        self.out = nn.Linear(2 * width, out)

    def forward(self, tokens: Tensor, valid: Tensor) -> Tensor:
        batch = tokens.shape[:-2]
        x = torch.relu(self.embed(tokens.reshape(-1, *tokens.shape[-2:])))  # [n, G, width]
        n = x.shape[0]
        x = torch.cat((self.null.expand(n, 1, -1).to(x.dtype), x), dim=1)
        invalid = ~torch.cat((valid.new_ones(n, 1), valid.reshape(n, -1)), dim=1)  # [n, G + 1]
        context = x.masked_fill(invalid.unsqueeze(-1), float("-inf")).amax(1, keepdim=True)
        x = torch.relu(self.mix(torch.cat((x, context.expand_as(x)), dim=-1)))
        weight = self.score(x).squeeze(-1).masked_fill(invalid, float("-inf")).softmax(-1)  # [n, G + 1]
        pooled = (weight.unsqueeze(-1).to(x.dtype) * x).sum(1)
        peak = x.masked_fill(invalid.unsqueeze(-1), float("-inf")).amax(1)
        return torch.relu(self.out(torch.cat((pooled, peak), dim=-1))).reshape(*batch, -1)


class Encoder(nn.Module):
    """Observation parts to the shared hidden vector (the trunk included)."""

    def __init__(self, shapes: ObservationShapes, cfg: ModelConfig, goals: GoalEncoding = "flat") -> None:
        super().__init__()
        self.shapes, self.cfg = shapes, cfg
        H, G, R, L = shapes.history, shapes.goals, shapes.robots, shapes.lidar_bins
        # Each stride-2 convolution pads circularly by k // 2. Where every layer but the last
        # halves an even length, its output is itself periodic, so one wider circular pad of
        # the *input* (k // 2 * (2^n - 1) beams) yields every later layer's padding for free:
        # the same function without padding copies (and their backward) between layers.
        pad, lengths = cfg.lidar_kernel // 2, [L]
        for _ in cfg.lidar_channels:
            lengths.append((lengths[-1] + 1) // 2)
        periodic = all(n % 2 == 0 for n in lengths[:-2])
        self.input_pad = pad * (2 ** len(cfg.lidar_channels) - 1) if periodic else 0
        """Beams of circular padding added to the scan before the convolutions (0: each pads)."""
        convs: list[nn.Module] = []
        channels = 2 * H
        for out in cfg.lidar_channels:
            layer_pad = {"padding": 0} if periodic else {"padding": pad, "padding_mode": "circular"}
            conv = LidarConv1d(channels, out, cfg.lidar_kernel, stride=2, **layer_pad)
            conv.channels_last = cfg.lidar_channels_last
            convs += [conv, nn.ReLU()]
            channels = out
        length = self.pool_input_length = lengths[-1]
        if cfg.lidar_pool:
            convs.append(LidarMaxPool(length, cfg.lidar_pool))
            length = cfg.lidar_pool
        self.lidar = nn.Sequential(*convs, nn.Flatten(), nn.Linear(channels * length, cfg.lidar_embed), nn.ReLU())
        if goals not in get_args(GoalEncoding):
            raise ValueError(f"goals must be one of {', '.join(get_args(GoalEncoding))}, not {goals!r}")
        self.goal_encoding = goals
        if goals == "flat":
            flags = G * (shapes.claimed_flags + shapes.assignment)
            self.goals = nn.Sequential(nn.Linear(H * 4 * G + flags, cfg.goal_embed), nn.ReLU())
            self.others = nn.Sequential(nn.Linear(H * (R - 1) * 4 * G, cfg.others_embed), nn.ReLU())
        else:  # a token per goal: the robot's features of it, each teammate's, its two flags
            flags = shapes.claimed_flags + shapes.assignment
            self.goal_tokens = GoalSet(H * 4 * R + flags, cfg.goal_embed, cfg.goal_embed + cfg.others_embed)
        self.input_names = observation_names(shapes)
        """The observation entries ``forward`` takes, in order."""
        width = cfg.lidar_embed + cfg.goal_embed + cfg.others_embed + 1
        if shapes.movers:
            self.movers = nn.Sequential(nn.Linear(shapes.movers * 4, cfg.movers_embed), nn.ReLU())
            width += cfg.movers_embed
        self.trunk = _mlp([width, *cfg.trunk], nn.ReLU)
        self.out_features = cfg.trunk[-1]
        feature_scale = torch.tensor([cfg.distance_scale, 1.0 / torch.pi, cfg.rate_scale, cfg.rate_scale])
        self.register_buffer("feature_scale", feature_scale.view(4, 1), persistent=False)
        self.register_buffer("lidar_scale", torch.tensor([cfg.lidar_scale, cfg.lidar_rate_scale]).view(2, 1), persistent=False)
        self.register_buffer("time_scale", torch.tensor(cfg.time_scale), persistent=False)
        mover_scale = torch.tensor([cfg.mover_position_scale] * 2 + [cfg.mover_velocity_scale] * 2)
        self.register_buffer("mover_scale", mover_scale, persistent=False)
        self.autocast_dtype: torch.dtype | None = None
        """Run the encoder and trunk under ``torch.autocast`` in this dtype (``set_precision``);
        the output is float32 either way, so the heads and the loss stay in float32."""

    def forward(self, *observation: Tensor) -> Tensor:
        """The hidden vector of the observation entries ``input_names``, in that order."""
        named = dict(zip(self.input_names, observation, strict=True))
        if self.autocast_dtype is None:
            return self._encode(**named)
        with torch.autocast(observation[0].device.type, dtype=self.autocast_dtype):
            return self._encode(**named).float()

    def _encode(
        self,
        goals: Tensor,
        others: Tensor,
        lidar: Tensor,
        time: Tensor,
        goal_mask: Tensor,
        other_mask: Tensor,
        goal_claimed: Tensor | None = None,
        movers: Tensor | None = None,
        mover_mask: Tensor | None = None,
        goal_assigned: Tensor | None = None,
    ) -> Tensor:
        batch = goals.shape[:-3]
        gm = goal_mask.to(goals.dtype)  # [*, G]
        g = _scaled(goals, self.feature_scale) * gm.unsqueeze(-2).unsqueeze(-3)  # [*, H, 4, G]
        om = other_mask.to(goals.dtype)[..., None, :, None, None] * gm[..., None, None, None, :]
        o = _scaled(others, self.feature_scale) * om  # [*, H, R-1, 4, G]
        if self.goal_encoding == "flat":
            parts = [g.reshape(*batch, -1)]
            if self.shapes.claimed_flags:
                parts.append(goal_claimed * gm)
            if self.shapes.assignment:
                parts.append(goal_assigned * gm)
            x_goal_part = torch.cat((self.goals(torch.cat(parts, dim=-1)), self.others(o.reshape(*batch, -1))), dim=-1)
        else:
            G = gm.shape[-1]
            parts = [g.reshape(*batch, -1, G), o.reshape(*batch, -1, G)]  # [*, H*4, G], [*, H*(R-1)*4, G]
            if self.shapes.claimed_flags:
                parts.append((goal_claimed * gm).unsqueeze(-2))
            if self.shapes.assignment:
                parts.append((goal_assigned * gm).unsqueeze(-2))
            x_goal_part = self.goal_tokens(torch.cat(parts, dim=-2).transpose(-1, -2), goal_mask)
        scan = _scaled(lidar, self.lidar_scale).reshape(-1, 2 * self.shapes.history, self.shapes.lidar_bins)
        x_lidar = self.lidar(wrap_pad(scan, self.input_pad)).reshape(*batch, -1)
        parts = [x_lidar, x_goal_part]
        if self.shapes.movers:
            m = _scaled(movers, self.mover_scale) * mover_mask.to(movers.dtype).unsqueeze(-1)  # [*, K, 4]
            parts.append(self.movers(m.reshape(*batch, -1)))
        x = torch.cat((*parts, _scaled(time, self.time_scale)), dim=-1)
        return self.trunk(x)

    def for_inference(self) -> Encoder:
        """A copy for evaluation and export computing the same function with fewer operations
        per call: the constant input scales multiplied into the first layer that reads each
        input (first convolution, goal and other-robot layers, the trunk's time column), so
        their element-wise products leave the graph; any per-layer circular padding becomes
        ``WrapPad``; the adaptive pooling becomes ``WindowMaxPool1d`` (exportable). Outputs
        agree with ``self`` up to float rounding (tests); not for training (the folded
        parameters are the scaled ones).
        """
        enc = copy.deepcopy(self)
        H, G, R = self.shapes.history, self.shapes.goals, self.shapes.robots
        layers: list[nn.Module] = []
        first_conv = True
        with torch.no_grad():
            for m in enc.lidar:
                if isinstance(m, nn.Conv1d):
                    conv = nn.Conv1d(m.in_channels, m.out_channels, m.kernel_size, stride=m.stride)
                    conv.weight.copy_(m.weight)
                    conv.bias.copy_(m.bias)
                    if first_conv:  # input channel h * 2 + j carries lidar part j of frame h
                        conv.weight.mul_(self.lidar_scale.repeat(H, 1).view(1, 2 * H, 1))
                        first_conv = False
                    layers += [WrapPad(m.padding[0]), conv] if m.padding_mode == "circular" else [conv]
                elif isinstance(m, nn.AdaptiveMaxPool1d):  # ONNX has no adaptive pooling
                    layers.append(WindowMaxPool1d(self.pool_input_length, m.output_size))
                else:
                    layers.append(m)
            enc.lidar = nn.Sequential(*layers)
            if self.goal_encoding == "flat":
                goal_features = H * 4 * G  # then the G claimed and G assigned flags, which are not scaled
                enc.goals[0].weight[:, :goal_features].mul_(self.feature_scale.expand(H, 4, G).reshape(-1))
                enc.others[0].weight.mul_(self.feature_scale.expand(H, R - 1, 4, G).reshape(-1))
            else:  # token features: own (H, 4), teammates' (H, R-1, 4), then the unscaled flags
                scale = self.feature_scale.view(4).repeat(H * R)
                enc.goal_tokens.embed.weight[:, : H * R * 4].mul_(scale)
            if self.shapes.movers:
                enc.movers[0].weight.mul_(self.mover_scale.repeat(self.shapes.movers))
            enc.trunk[0].weight[:, -1].mul_(self.time_scale)  # time: the trunk input's last column
        enc.feature_scale = enc.lidar_scale = enc.time_scale = enc.mover_scale = None
        return enc.eval()


class PolicyHead(nn.Module):
    """tanh layers, then one logit vector per action head."""

    def __init__(self, width: int, cfg: ModelConfig, bins: int) -> None:
        super().__init__()
        self.body = _mlp([width, *cfg.policy_hidden], nn.Tanh)
        self.heads = nn.ModuleList(nn.Linear(cfg.policy_hidden[-1], bins) for _ in ACTION_NAMES)

    def forward(self, hidden: Tensor) -> tuple[Tensor, ...]:
        h = self.body(hidden)
        return tuple(head(h) for head in self.heads)


class TeamMean(nn.Module):
    """For every robot, the mean of its teammates' features (the other robots in the episode;
    zero for a robot without any): permutation-invariant, whatever the team size."""

    def forward(self, features: Tensor, active: Tensor) -> Tensor:
        a = active.to(features.dtype)  # [..., R, 1]
        total = (features * a).sum(-2, keepdim=True)
        return (total - features * a) / (a.sum(-2, keepdim=True) - a).clamp_min(1.0)


class ConcatMLP(nn.Module):
    """An MLP on its inputs concatenated along the last dimension."""

    def __init__(self, mlp: nn.Module) -> None:
        super().__init__()
        self.mlp = mlp

    def forward(self, *parts: Tensor) -> Tensor:
        return self.mlp(torch.cat(parts, dim=-1))


def warm_start(model: nn.Module, weights: dict[str, Tensor], source: ObservationShapes) -> dict[str, Tensor]:
    """A state dict for ``model`` that starts it from ``weights``, a network of the same
    configuration trained on observations of shapes ``source``.

    Where ``model`` reads the same observation, that is ``weights``. Where it also reads inputs
    that ``source`` did not, tracked movers (``observation.movers``) or the team matching's goal
    (``observation.assignment``), the weights that read them start at zero: the trunk's columns
    for the mover embedding (the mover layer keeps ``model``'s initialisation), the goal layer's
    columns for the assigned flags. ``model`` computes the function of ``weights`` until training
    moves them. ``ValueError`` naming both shapes if they differ otherwise."""
    encoder = encoder_of(model)
    target = encoder.shapes
    same_otherwise = replace(source, movers=target.movers, assignment=target.assignment) == target
    if not same_otherwise or source.movers not in (0, target.movers) or source.assignment > target.assignment:
        raise ValueError(f"observation shapes differ beyond added tracked movers or assignment: checkpoint {source}, network {target}")
    if source == target:
        return weights
    name = {id(p): n for n, p in model.named_parameters()}
    cfg, out = encoder.cfg, dict(weights)

    def zero_columns(layer: nn.Linear, at: int, count: int) -> None:
        w = out[name[id(layer.weight)]]
        out[name[id(layer.weight)]] = torch.cat((w[:, :at], w.new_zeros(w.shape[0], count), w[:, at:]), dim=1)

    if source.movers != target.movers:  # trunk input: lidar, goals, others, movers, time
        zero_columns(encoder.trunk[0], cfg.lidar_embed + cfg.goal_embed + cfg.others_embed, cfg.movers_embed)
    if source.assignment != target.assignment:  # the assigned flags come last in the goal layer's input
        layer = encoder.goals[0] if encoder.goal_encoding == "flat" else encoder.goal_tokens.embed
        added = target.goals if encoder.goal_encoding == "flat" else 1
        zero_columns(layer, layer.in_features - added, added)
    own = model.state_dict()
    return {**{k: v for k, v in own.items() if k not in out}, **out}


Critic = Literal["decentralized", "centralized"]


def observation_names(shapes: ObservationShapes) -> list[str]:
    """The observation entries the encoder reads, in its argument order."""
    names = ["goals", "others", "lidar", "time", "goal_mask", "other_mask"]
    if shapes.claimed_flags:
        names.append("goal_claimed")
    if shapes.movers:
        names += ["movers", "mover_mask"]
    if shapes.assignment:
        names.append("goal_assigned")
    return names


def observation_keys(shapes: ObservationShapes) -> list[tuple[str, str, str]]:
    """The encoder's input keys, in its argument order."""
    return [(*OBS, n) for n in observation_names(shapes)]


def make_actor_critic(
    shapes: ObservationShapes,
    *,
    preset: Literal["default", "paper"] | ModelConfig = "default",
    action_spec=None,
    memory: Memory = "none",
    critic: Critic = "decentralized",
    goals: GoalEncoding = "flat",
) -> ActorValueOperator:
    """The actor-critic: ``.get_policy_operator()`` samples ``("agents", "action", name)`` with
    per-head log-probs; ``.get_value_operator()`` writes ``("agents", "state_value")``.

    ``memory``: ``gru`` or ``lstm`` puts a ``RecurrentCore`` (as wide as the trunk) between the
    trunk and the heads, which then read its output; ``none``: the heads read the trunk.

    ``critic``: ``centralized`` (MAPPO-style, the actor stays decentralized) gives the value
    head the mean of the teammates' trunk outputs (``TeamMean``, written as ``TEAM``) besides
    the robot's own; ``decentralized``: its own only. ``loss_value_head`` is what a loss runs.

    ``goals``: ``flat`` (the goal and teammate features through linear layers) or ``set``
    (``GoalSet`` over one token per goal, as wide as the two flat embeddings together).

    ``ExplorationType.DETERMINISTIC`` (``set_exploration_type``) picks the most probable bin of
    each head, as the paper does at test time.
    """
    cfg = PRESETS[preset] if isinstance(preset, str) else preset
    encoder = Encoder(shapes, cfg, goals)
    common = TensorDictModule(encoder, in_keys=observation_keys(shapes), out_keys=[HIDDEN])
    features = HIDDEN
    if memory != "none":
        common = TensorDictSequential(common, RecurrentCore(memory, encoder.out_features, encoder.out_features))
        features = MEMORY
    head = TensorDictModule(
        PolicyHead(encoder.out_features, cfg, shapes.action_bins),
        in_keys=[features],
        out_keys=[("agents", "params", name, "logits") for name in ACTION_NAMES],
    )
    actor = ProbabilisticActor(
        head,
        in_keys=[("agents", "params")],
        out_keys=[("agents", "action", name) for name in ACTION_NAMES],
        distribution_class=CompositeDistribution,
        distribution_kwargs={
            "distribution_map": {name: torch.distributions.Categorical for name in ACTION_NAMES},
            "name_map": {name: ("agents", "action", name) for name in ACTION_NAMES},
        },
        return_log_prob=True,
        spec=action_spec,
    )
    if critic == "decentralized":
        value = ValueOperator(
            _mlp([encoder.out_features, *cfg.value_hidden, 1], nn.Tanh, last_act=False),
            in_keys=[features],
            out_keys=[("agents", "state_value")],
        )
    elif critic == "centralized":
        team = TensorDictModule(TeamMean(), in_keys=[features, SLOT_ACTIVE], out_keys=[TEAM])
        value = TensorDictSequential(team, ValueOperator(
            ConcatMLP(_mlp([2 * encoder.out_features, *cfg.value_hidden, 1], nn.Tanh, last_act=False)),
            in_keys=[features, TEAM],
            out_keys=[("agents", "state_value")],
        ))
    else:
        raise ValueError(f"critic must be decentralized or centralized, not {critic!r}")
    return ActorValueOperator(common, actor, value)


def loss_value_head(model: ActorValueOperator) -> TensorDictModule:
    """The value head as a loss runs it on a minibatch of single agent-steps: the robot's
    features (which the actor writes first) and, for a centralized critic, its teammates' mean
    as collected (the minibatch holds no teammates to pool)."""
    head = model.get_value_head()
    return head.module[1] if isinstance(head, TensorDictSequential) else head


Precision = Literal["float32", "bfloat16", "auto"]


def bf16_is_fast(device: torch.device | str) -> bool:
    """Whether bfloat16 matrix products are faster than float32 here: CUDA with bf16 support,
    or a CPU with AMX tiles or AVX512-BF16 dot products (on other CPUs bfloat16 is emulated and
    slower than float32; benchmarks/RESULTS.md has the measurements)."""
    device = torch.device(device)
    if device.type == "cuda":
        return torch.cuda.is_bf16_supported()
    if device.type != "cpu":
        return False
    checks = (getattr(torch.cpu, name, None) for name in ("_is_amx_tile_supported", "_is_avx512_bf16_supported"))
    return any(check is not None and bool(check()) for check in checks)


def encoder_of(model: ActorValueOperator) -> Encoder:
    """The ``Encoder`` (observation encoders and shared trunk) of a ``make_actor_critic`` model:
    the module of its common operator (``ActorValueOperator`` keeps it first), or of that
    operator's first part where a recurrent core follows it."""
    return encoder_operator_of(model).module


def encoder_operator_of(model: ActorValueOperator) -> TensorDictModule:
    """The ``TensorDictModule`` that runs the ``Encoder``: observation entries in, ``HIDDEN`` out."""
    common = model.module[0]
    return common.module[0] if isinstance(common, TensorDictSequential) else common


def recurrent_core_of(model: ActorValueOperator) -> RecurrentCore | None:
    """The ``RecurrentCore`` of a ``make_actor_critic(memory=gru | lstm)`` model, else None."""
    common = model.module[0]
    return common.module[1] if isinstance(common, TensorDictSequential) else None


def policy_head_of(model: ActorValueOperator) -> PolicyHead:
    """The ``PolicyHead`` (two categorical heads' logits) of a ``make_actor_critic`` model."""
    return model.get_policy_head().module[0].module


def set_precision(model: ActorValueOperator, precision: Precision, device: torch.device | str) -> torch.dtype:
    """Set the compute dtype of the encoder and trunk; returns the one in use.

    Parameters, the optimizer and the heads stay float32 (mixed precision): ``bfloat16`` only
    changes the dtype of the encoder's and trunk's products, in collection and in the loss
    alike, so the log-probabilities PPO compares come from the same arithmetic.
    """
    if precision not in get_args(Precision):
        raise ValueError(f"precision must be one of {', '.join(get_args(Precision))}, not {precision!r}")
    use_bf16 = precision == "bfloat16" or (precision == "auto" and bf16_is_fast(device))
    encoder_of(model).autocast_dtype = torch.bfloat16 if use_bf16 else None
    return torch.bfloat16 if use_bf16 else torch.float32


def count_parameters(module: nn.Module) -> int:
    """Trainable parameters (a shared trunk counts once)."""
    return sum(p.numel() for p in {id(p): p for p in module.parameters() if p.requires_grad}.values())
