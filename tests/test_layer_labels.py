"""``robots.layers_mode: label``: the safety layers judge the policy's commands without acting,
and ``LayerImitationPPOLoss`` imitates their bins on the policy's own states."""

import pytest
import torch

from mrta.envs import make_env
from mrta.envs.actions import ACTION_BINS, bin_speeds
from mrta.envs.scenario import ScenarioError, load_scenario
from mrta.train.cli import main

LAYERS = {"stop_distance": 0.005, "mover_shield": 1.0, "stall_recovery": 1.5, "held_goal_margin": 0.01,
          "max_reverse_speed": 0.0}


def actions(B: int, R: int, steps: int, seed: int = 0) -> list[dict]:
    g = torch.Generator().manual_seed(seed)
    return [{"linear": torch.randint(ACTION_BINS, (B, R), generator=g),
             "angular": torch.randint(ACTION_BINS, (B, R), generator=g)} for _ in range(steps)]


def run(env, acts):
    """Each step's robot positions, applied commands and output, the same actions every run."""
    td = env.reset(seed=3)
    out = []
    for a in acts:
        td["agents", "action"] = a
        td = env.step(td)["next"]
        out.append((env.world.robot_pos.clone(), env.world.robot_cmd.clone(), td.clone()))
    return out


def test_label_mode_drives_the_policys_commands_and_reports_the_layers():
    B, steps = 16, 60
    acts = actions(B, 4, steps)
    bare = run(make_env("full", num_envs=B, robots={"max_reverse_speed": 0.0}), acts)
    label_env = make_env("full", num_envs=B, robots={**LAYERS, "layers_mode": "label"})
    labelled = run(label_env, acts)
    acting = run(make_env("full", num_envs=B, robots=LAYERS), acts[:1])
    for (pos, cmd, _), (pos_l, cmd_l, _) in zip(bare, labelled, strict=True):  # the same motion as no layers
        assert torch.equal(pos, pos_l) and torch.equal(cmd, cmd_l)
    # from the same first state, the labels are the bins of what the acting layers executed
    _, executed, _ = acting[0]
    lin, ang = label_env.layers.bins(executed[..., 0], executed[..., 1])
    first = labelled[0][2]["agents"]
    assert torch.equal(first["layer_action", "linear"], lin) and torch.equal(first["layer_action", "angular"], ang)
    # an unflagged label is the policy's own bins, or a reverse (bin 0) the bins cannot drive
    for a, (_, _, nxt) in zip(acts, labelled, strict=True):
        quiet = ~nxt["agents", "layer_intervened"].squeeze(-1) & nxt["agents", "active"].squeeze(-1)
        lin, ang = nxt["agents", "layer_action", "linear"][quiet], nxt["agents", "layer_action", "angular"][quiet]
        own = (lin == a["linear"][quiet]) & (ang == a["angular"][quiet])
        assert bool((own | (lin == 0)).all())
    hits = torch.stack([n["agents", "layer_intervened"] for _, _, n in labelled])
    assert 0 < hits.float().mean() < 0.5  # random commands in clutter: the layers step in sometimes


def test_bins_invert_bin_speeds_and_round_a_cap_down():
    env = make_env("single", num_envs=1, robots={"stop_distance": 0.005, "max_reverse_speed": 0.0, "layers_mode": "label"})
    idx = torch.arange(ACTION_BINS)
    lin, ang = torch.meshgrid(idx, idx, indexing="ij")
    v, w = bin_speeds(env.spec, lin, ang)
    back_lin, back_ang = env.layers.bins(v, w)
    assert torch.equal(back_lin, lin) and torch.equal(back_ang, ang)
    step = 0.26 / (ACTION_BINS - 1)
    got, _ = env.layers.bins(torch.tensor([2.9 * step, -0.26, 0.3]), torch.zeros(3))
    assert got.tolist() == [2, 0, ACTION_BINS - 1]  # a cap between bins 2 and 3; a reverse; over the top


def test_a_label_is_a_driving_robots_changed_command_the_bins_can_drive():
    env = make_env("single", num_envs=1, robots={"stop_distance": 0.005, "max_reverse_speed": 0.0, "layers_mode": "label"})
    v, w = torch.full((1, 4), 0.26), torch.zeros(1, 4)
    v_layers = torch.tensor([[0.26, 0.1, -0.26, 0.1]])  # unchanged, capped, reversed, capped but parked
    driving = torch.tensor([[True, True, True, False]])
    out = env.layers.labels(v, w, v_layers, w, driving)
    assert out["layer_intervened"].squeeze(-1).tolist() == [[False, True, False, False]]
    assert out["layer_action", "linear"].tolist() == [[16, 6, 0, 6]]


@pytest.mark.parametrize(("overrides", "message"), [
    ({"layers_mode": "bogus"}, "robots.layers_mode must be 'act' or 'label'"),
    ({"layers_mode": "label"}, "robots.layers_mode 'label' needs a safety layer on"),
])
def test_bad_layers_mode_is_named(overrides, message):
    with pytest.raises(ScenarioError, match=message):
        load_scenario("full", robots=overrides)


def test_imitation_loss_trains_and_logs(tmp_path):
    layers = [f"env.overrides.robots.{k}={v}" for k, v in LAYERS.items()]
    args = ["preset=smoke", f"runs_dir={tmp_path}", "exp_name=imit", "env.scenario=full", "env.overrides.episode.t_max=20.0",
            *layers, "env.overrides.robots.layers_mode=label", "ppo.loss=LayerImitationPPOLoss",
            "ppo.loss_kwargs={imitation_coeff: 2.0}", "collector.total_frames=1024"]
    assert main(args) == 0
    scalars = tmp_path / "imit" / "logs" / "scalars" / "train"
    fraction = [float(r.split(",")[1]) for r in (scalars / "imitation_fraction.csv").read_text().splitlines()]
    loss = [float(r.split(",")[1]) for r in (scalars / "loss_imitation.csv").read_text().splitlines()]
    assert len(loss) == 4 and all(x >= 0 for x in loss) and sum(fraction) > 0 and sum(loss) > 0


def test_imitation_loss_without_labels_is_named(tmp_path, capsys):
    assert main(["preset=smoke", f"runs_dir={tmp_path}", "exp_name=nolabels", "ppo.loss=LayerImitationPPOLoss"]) == 2
    assert "layers_mode=label" in capsys.readouterr().err
