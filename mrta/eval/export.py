"""``python scripts/export.py checkpoint=PATH format=torchscript|onnx out=FILE``

A standalone actor for one robot, to run on the robot itself: its observation tensors in (no
batch dimension needed, but one is accepted), the two action bins out (the most probable bin
of each head, as at evaluation). No torchrl or tensordict is needed to run the exported file.
Inputs, in order: goals [H, 4, G], others [H, R-1, 4, G], lidar [H, 2, L], time [1],
goal_mask [G] (bool), other_mask [R-1] (bool), goal_claimed [G] (float 0/1; ignored by models
trained without observation.claimed_flags); a model trained with ``observation.movers: K``
takes movers [K, 4] and mover_mask [K] (bool) next; one trained with ``observation.assignment``
takes goal_assigned [G] (float one-hot, or all 0) after those; a recurrent model (``model.memory: gru |
lstm``) takes recurrent_state [S, 1, width] last (zeros at an episode's start) and returns
next_recurrent_state, to pass in at the next step (``input_names``).
"""

from __future__ import annotations

import copy
import dataclasses
import json
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import torch
from torch import Tensor, nn

from mrta.config import ConfigError, build, cli_args, new_output, parse_overrides, require_extra
from mrta.deploy.runner import (
    ACTOR_INPUTS as INPUT_NAMES,  # the input names: one definition, the runner's
)
from mrta.deploy.runner import ASSIGNMENT_INPUT, MOVER_INPUTS, RECURRENT_INPUT
from mrta.envs.actions import ACTION_BINS
from mrta.models.memory import cell_step
from mrta.models.policy import (
    Encoder,
    ObservationShapes,
    PolicyHead,
    encoder_of,
    policy_head_of,
    recurrent_core_of,
)

OUTPUT_NAMES = ["linear_bin", "angular_bin"]


def input_names(shapes: ObservationShapes, recurrent: bool) -> list[str]:
    """The inputs of the exported actor of a model with these observation shapes, in order:
    ``INPUT_NAMES``, then ``MOVER_INPUTS`` (``observation.movers``), ``ASSIGNMENT_INPUT``
    (``observation.assignment``), ``RECURRENT_INPUT``."""
    return [*INPUT_NAMES, *(MOVER_INPUTS if shapes.movers else []), *([ASSIGNMENT_INPUT] if shapes.assignment else []),
            *([RECURRENT_INPUT] if recurrent else [])]


class RobotActor(nn.Module):
    """Encoder + policy head of the shared network (and its recurrent core, where it has one),
    greedy action for one robot; takes the tensors ``input_names`` in that order."""

    def __init__(self, encoder: Encoder, head: PolicyHead, rnn: nn.GRU | nn.LSTM | None = None) -> None:
        super().__init__()
        self.encoder, self.head, self.rnn = encoder, head, rnn
        self.input_names = input_names(encoder.shapes, rnn is not None)

    def forward(self, *inputs: Tensor) -> tuple[Tensor, ...]:
        named = dict(zip(self.input_names, inputs, strict=True))
        hidden = self.encoder(*(named[n] for n in self.encoder.input_names))
        if self.rnn is None:
            lin, ang = self.head(hidden)
            return lin.argmax(-1), ang.argmax(-1)
        batch = hidden.shape[:-1]
        recurrent_state = named[RECURRENT_INPUT]
        state = recurrent_state.reshape(-1, *recurrent_state.shape[-3:])
        memory, nxt = cell_step(self.rnn, hidden.reshape(-1, hidden.shape[-1]), state)
        lin, ang = self.head(memory.reshape(*batch, -1))
        return lin.argmax(-1), ang.argmax(-1), nxt.reshape(recurrent_state.shape)


def robot_actor(model) -> RobotActor:
    """The ``RobotActor`` sharing the weights of an ``ActorValueOperator`` from ``make_actor_critic``."""
    core = recurrent_core_of(model)
    return RobotActor(encoder_of(model), policy_head_of(model), None if core is None else core.torch_rnn).eval()


def inference_actor(model) -> RobotActor:
    """The ``RobotActor`` of ``model`` with its encoder ``for_inference`` (input scales folded
    into the first layers): the same actions, fewer operators per call
    (benchmarks/RESULTS.md). A copy: ``model`` is left as it is."""
    actor = robot_actor(model)
    return RobotActor(actor.encoder.for_inference(), copy.deepcopy(actor.head), copy.deepcopy(actor.rnn)).eval()


def example_inputs(shapes: ObservationShapes, batch: tuple[int, ...] = ()) -> tuple[Tensor, ...]:
    """Random inputs of one robot's observation (``batch`` leading dims): ``INPUT_NAMES``, then
    ``MOVER_INPUTS`` where the shapes have movers, ``ASSIGNMENT_INPUT`` where they have it."""
    H, G, R, L, K = shapes.history, shapes.goals, shapes.robots, shapes.lidar_bins, shapes.movers
    g = torch.Generator().manual_seed(0)
    inputs = (
        torch.randn(*batch, H, 4, G, generator=g),
        torch.randn(*batch, H, R - 1, 4, G, generator=g),
        torch.rand(*batch, H, 2, L, generator=g) * 3.5,
        torch.rand(*batch, 1, generator=g),
        torch.ones(*batch, G, dtype=torch.bool),
        torch.ones(*batch, R - 1, dtype=torch.bool),
        (torch.rand(*batch, G, generator=g) < 0.5).float(),
    )
    if K:
        inputs += (torch.randn(*batch, K, 4, generator=g), torch.rand(*batch, K, generator=g) < 0.7)
    if shapes.assignment:  # a one-hot goal
        inputs += (torch.eye(G)[torch.randint(G, batch, generator=g)],)
    return inputs


@dataclass(frozen=True)
class ExportConfig:
    checkpoint: str = ""
    """The training checkpoint to export."""
    format: Literal["torchscript", "onnx"] = "torchscript"
    """torchscript (.pt, torch.jit.load) or onnx (.onnx, onnxruntime)."""
    out: str = ""
    """The file to write (not overwritten if it exists)."""


def export(checkpoint: str | Path, fmt: str, out: str | Path) -> Path:
    """Write the actor of ``checkpoint``; an ONNX file carries the scenario the policy runs in
    (its training scenario plus ``env.deploy``: the safety layers) as ``mrta.scenario``
    metadata (JSON), which ``mrta.deploy.PolicyRunner`` reads."""
    from mrta.envs import load_scenario
    from mrta.train.checkpoint import load_model
    from mrta.train.config import deploy_overrides

    out = Path(out)
    model, cfg, _ = load_model(checkpoint)
    actor = inference_actor(model)
    scenario = load_scenario(cfg.env.scenario, **deploy_overrides(cfg))
    inputs = example_inputs(actor.encoder.shapes, (1,))
    output_names = OUTPUT_NAMES
    if actor.rnn is not None:
        states = 1 if isinstance(actor.rnn, nn.GRU) else 2
        inputs = (*inputs, inputs[0].new_zeros(1, states, actor.rnn.num_layers, actor.rnn.hidden_size))
        output_names = [*OUTPUT_NAMES, "next_recurrent_state"]
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(out.name + ".tmp")
    if fmt == "torchscript":
        traced = torch.jit.trace(actor, inputs)
        traced.save(str(tmp))
    else:
        torch.onnx.export(actor, inputs, str(tmp), input_names=actor.input_names, output_names=output_names,
                          dynamo=True, external_data=False)
        add_metadata(tmp, {"mrta.scenario": json.dumps(dataclasses.asdict(scenario)),
                           "mrta.action_bins": str(ACTION_BINS)})
    tmp.replace(out)
    return out


def add_metadata(path: Path, entries: dict[str, str]) -> None:
    """Set ``metadata_props`` of the ONNX file at ``path`` (in place)."""
    import onnx

    model = onnx.load(str(path))
    for key, value in entries.items():
        prop = model.metadata_props.add()
        prop.key, prop.value = key, value
    onnx.save(model, str(path))


def main(argv: list[str] | None = None) -> int:
    args = cli_args(argv, __doc__)
    if args is None:
        return 0
    try:
        cfg = build(ExportConfig, parse_overrides(args))
        if not cfg.checkpoint:
            raise ConfigError("checkpoint=PATH is required")
        if not cfg.out:
            raise ConfigError("out=FILE is required")
        if cfg.format == "onnx":
            for module in ("onnx", "onnxscript"):
                require_extra(module, "format=onnx", "export")
        new_output("out", cfg.out)
        path = export(cfg.checkpoint, cfg.format, cfg.out)
    except (ConfigError, FileNotFoundError) as e:  # CheckpointError is a ConfigError
        print(f"export: error: {e}", file=sys.stderr)
        return 2
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
