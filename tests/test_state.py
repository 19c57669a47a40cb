"""The arena state as one typed container (mrta/envs/state.py) behind the world's field names."""

import pytest
import torch

from mrta.envs import make_env
from mrta.envs.state import STATE_FIELDS, ArenaState


def test_every_world_name_is_a_field_of_the_state():
    w = make_env("full", num_envs=3).world
    assert isinstance(w.state, ArenaState) and w.state.batch_size == torch.Size([3])
    for name, (group, field) in STATE_FIELDS.items():
        assert getattr(w, name) is getattr(getattr(w.state, group), field), name
        assert getattr(w, name).shape[0] == 3


def test_a_field_of_another_shape_dtype_or_device_is_refused():
    w = make_env("full", num_envs=2).world
    with pytest.raises(ValueError, match=r"World.box_half: .*\(2, 6\) on cpu, expected .*\(2, 6, 2\) on cpu"):
        w.box_half = torch.zeros(2, 6)  # box_yaw's shape: a swapped argument
    with pytest.raises(ValueError, match="World.robot_active: torch.float32"):
        w.robot_active = torch.zeros(2, 4)
    with pytest.raises(ValueError, match="World.robot_pos: .* on meta, expected .* on cpu"):
        w.robot_pos = torch.zeros_like(w.robot_pos, device="meta")
    w.robot_pos = w.robot_pos + 0.1  # the same shape and dtype: fine
    with pytest.raises(AttributeError, match="no attribute 'robot_speed'"):
        w.robot_speed  # noqa: B018


def test_a_reset_copies_the_state_so_earlier_references_keep_their_values():
    env = make_env("full", num_envs=2)
    w = env.world
    held = w.robot_pos
    before = held.clone()
    w.reset(torch.tensor([True, False]))
    assert torch.equal(held, before)  # the previous step's output still reads what it read
    assert not torch.equal(w.robot_pos[0], before[0]) and torch.equal(w.robot_pos[1], before[1])
