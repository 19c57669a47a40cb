import pytest
import torch
from torchrl.envs.utils import ExplorationType, set_exploration_type

from mrta.envs import make_env
from mrta.models import ObservationShapes, count_parameters, make_actor_critic
from mrta.models.policy import encoder_of


@pytest.fixture(scope="module")
def setup():
    env = make_env("full", num_envs=4, robots={"count": 3}, goals={"count": 3})
    env.set_seed(0)
    td = env.reset()
    torch.manual_seed(0)
    ac = make_actor_critic(ObservationShapes.from_spec(env.observation_spec), action_spec=env.full_action_spec)
    return env, td, ac


def test_paper_preset_parameter_count():
    shapes = ObservationShapes.from_spec(make_env("paper", num_envs=1).observation_spec)
    n = count_parameters(make_actor_critic(shapes, preset="paper"))
    print(f"paper preset: {n:,} parameters (paper: 1,179,347)")
    assert n == 1_179_569  # the paper counts 1,179,347 (mrta/models/policy.py, the paper preset)


def test_outputs_and_shapes(setup):
    env, td, ac = setup
    with torch.no_grad():
        out = ac(td.clone())
    a = out["agents", "action"]
    assert a["linear"].shape == (4, 4) and a["angular"].shape == (4, 4)
    assert a["linear"].dtype == torch.int64 and int(a["linear"].max()) < 17
    assert out["agents", "state_value"].shape == (4, 4, 1)
    assert out["agents", "action", "linear_log_prob"].shape == (4, 4)
    env.step(out)  # the env accepts what the policy writes


def _with(td, key, value):
    td = td.clone()
    td[key] = value
    return td


def test_masked_goals_and_robots_cannot_change_the_output(setup):
    env, td, ac = setup
    obs = ("agents", "observation")
    pol = ac.get_policy_operator()
    with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
        ref = ac(td.clone())
        g = td[(*obs, "goals")].clone()
        g[..., 3] = torch.randn_like(g[..., 3]) * 100  # goal slot 3 is inactive
        o = td[(*obs, "others")].clone()
        o[:, 0, :, 2] = torch.randn_like(o[:, 0, :, 2]) * 100  # robot 0's third other is robot 3: inactive
        o[..., 3] = 50.0  # inactive goal as seen by the others
        c = td[(*obs, "goal_claimed")].clone()
        c[..., 3] = 1.0
        noisy = _with(_with(_with(td, (*obs, "goals"), g), (*obs, "others"), o), (*obs, "goal_claimed"), c)
        out = ac(noisy)
        pol(noisy)
    for key in [("agents", "params", "linear", "logits"), ("agents", "params", "angular", "logits"), ("agents", "state_value")]:
        assert torch.allclose(out[key][:, :3], ref[key][:, :3], atol=1e-5), key
    # an active goal does change it
    g2 = td[(*obs, "goals")].clone()
    g2[..., 0, 0, 0] += 1.0
    with torch.no_grad():
        moved = ac(_with(td, (*obs, "goals"), g2))
    assert not torch.allclose(moved["agents", "state_value"], ref["agents", "state_value"])


def test_deterministic_mode_takes_the_most_probable_bin(setup):
    _, td, ac = setup
    with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
        out = ac(td.clone())
    for name in ("linear", "angular"):
        assert torch.equal(out["agents", "action", name], out["agents", "params", name, "logits"].argmax(-1))


def test_gradients_reach_the_shared_trunk_from_both_heads(setup):
    _, td, ac = setup
    out = ac(td.clone())
    trunk = encoder_of(ac).trunk[0].weight
    lp = out["agents", "action", "linear_log_prob"].sum()
    (g_pol,) = torch.autograd.grad(lp, trunk, retain_graph=True)
    (g_val,) = torch.autograd.grad(out["agents", "state_value"].sum(), trunk)
    assert g_pol.abs().sum() > 0 and g_val.abs().sum() > 0


@pytest.mark.parametrize(("bins", "channels", "padded_input"), [(90, (16, 32), True), (45, (16, 32), False), (360, (8, 8, 8), True), (16, (1,), True)])
def test_lidar_convolutions_are_circular(bins, channels, padded_input):
    """Beam 359 neighbours beam 0: the encoder's convolutions equal a chain of
    ``padding_mode="circular"`` convolutions with the same weights, whether it pads the input
    once (even lengths) or each layer."""
    from mrta.models.policy import Encoder, ModelConfig, wrap_pad

    shapes = ObservationShapes(history=2, goals=1, robots=2, lidar_bins=bins, claimed_flags=False)
    enc = Encoder(shapes, ModelConfig(lidar_channels=channels, lidar_kernel=5, lidar_pool=0))
    assert (enc.input_pad > 0) == padded_input
    convs = [m for m in enc.lidar if isinstance(m, torch.nn.Conv1d)]
    x = torch.randn(3, 4, bins)
    ref = x
    with torch.no_grad():
        for conv in convs:
            ref = torch.relu(torch.nn.functional.conv1d(torch.nn.functional.pad(ref, (2, 2), mode="circular"), conv.weight, conv.bias, stride=2))
        got = enc.lidar[: 2 * len(convs)](wrap_pad(x, enc.input_pad))
    assert got.shape == ref.shape
    assert torch.allclose(got, ref, atol=1e-5)


def _counting_conv2d(monkeypatch):
    calls, conv2d = [], torch.nn.functional.conv2d
    monkeypatch.setattr(torch.nn.functional, "conv2d", lambda *a, **k: calls.append(1) or conv2d(*a, **k))
    return calls


@pytest.mark.parametrize(("c_in", "c_out", "L", "k", "stride"), [(2, 16, 96, 5, 2), (16, 32, 46, 5, 2), (150, 32, 366, 5, 2), (3, 4, 11, 3, 1)])
def test_lidar_convolution_trains_as_conv1d(c_in, c_out, L, k, stride, monkeypatch):
    """A float32 CPU pass with gradients takes the channels-last path, and it gives nn.Conv1d's
    output and gradients (input, weight, bias) up to float32 rounding."""
    from mrta.models.policy import LidarConv1d

    torch.manual_seed(0)
    ref, conv = torch.nn.Conv1d(c_in, c_out, k, stride=stride), LidarConv1d(c_in, c_out, k, stride=stride)
    conv.load_state_dict(ref.state_dict())
    calls = _counting_conv2d(monkeypatch)
    x = torch.randn(7, c_in, L, requires_grad=True)
    y_ref, y = ref(x), conv(x)
    assert calls == [1] and y.shape == y_ref.shape
    assert torch.allclose(y, y_ref, atol=1e-5, rtol=1e-5)
    g = torch.randn_like(y)
    for got, want in zip(torch.autograd.grad(y, [x, conv.weight, conv.bias], g),
                         torch.autograd.grad(y_ref, [x, ref.weight, ref.bias], g), strict=True):
        assert got.shape == want.shape
        assert torch.allclose(got, want, atol=1e-5 * want.abs().max().item(), rtol=1e-5)


def test_lidar_convolution_leaves_other_passes_to_conv1d(monkeypatch):
    """Under autocast, with padding, or switched off, the layer is nn.Conv1d itself; without
    gradients it takes the channels-last path too."""
    from mrta.models.policy import LidarConv1d

    calls = _counting_conv2d(monkeypatch)
    conv = LidarConv1d(2, 4, 5, stride=2)
    x = torch.randn(3, 2, 20)
    with torch.autocast("cpu", dtype=torch.bfloat16):
        conv(x)
    LidarConv1d(2, 4, 5, stride=2, padding=2, padding_mode="circular")(x)
    conv.channels_last = False
    with torch.no_grad():
        assert torch.equal(conv(x), torch.nn.functional.conv1d(x, conv.weight, conv.bias, stride=2))
    assert calls == []
    conv.channels_last = True
    with torch.no_grad():
        assert torch.allclose(conv(x), torch.nn.functional.conv1d(x, conv.weight, conv.bias, stride=2), atol=1e-6)
    assert calls == [1]


def test_encoder_lidar_stack_is_the_same_function_channels_last():
    """The default encoder's convolutions, pooling and linear layer (channels-last convolutions,
    each reading the last one's layout) give plain nn.Conv1d's output, with gradients or without."""
    from mrta.models.policy import PRESETS, Encoder, LidarConv1d, ModelConfig

    shapes = ObservationShapes(history=1, goals=4, robots=4, lidar_bins=90, claimed_flags=True)
    enc = Encoder(shapes, ModelConfig())
    assert [m.channels_last for m in enc.lidar if isinstance(m, LidarConv1d)] == [True, True]
    paper = Encoder(shapes, PRESETS["paper"])
    assert [m.channels_last for m in paper.lidar if isinstance(m, LidarConv1d)] == [False, False]
    x = torch.randn(64, 2, 90 + 2 * enc.input_pad)
    got = enc.lidar(x)
    with torch.no_grad():
        grad_free = enc.lidar(x)
    for m in enc.lidar:
        if isinstance(m, LidarConv1d):
            m.channels_last = False
    with torch.no_grad():
        ref = enc.lidar(x)
    assert got.requires_grad and torch.allclose(got, ref, atol=1e-5) and torch.allclose(grad_free, ref, atol=1e-5)


@pytest.mark.parametrize(("n_in", "n_out"), [(23, 4), (90, 4), (45, 7), (5, 5)])
def test_window_max_pool_is_adaptive_max_pool(n_in, n_out):
    from mrta.models.policy import WindowMaxPool1d

    x = torch.randn(3, 2, n_in, requires_grad=True)
    ref, new = torch.nn.AdaptiveMaxPool1d(n_out)(x), WindowMaxPool1d(n_in, n_out)(x)
    assert torch.equal(ref, new)
    (g_ref,) = torch.autograd.grad(ref.sum(), x)
    (g_new,) = torch.autograd.grad(new.sum(), x)
    assert torch.equal(g_ref, g_new)


def test_bfloat16_precision_keeps_float32_outputs_and_weights(setup):
    from mrta.models.policy import bf16_is_fast, set_precision

    _, td, ac = setup
    with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
        ref = ac(td.clone())
        assert set_precision(ac, "bfloat16", "cpu") == torch.bfloat16
        try:
            low = ac(td.clone())
        finally:
            set_precision(ac, "float32", "cpu")
        again = ac(td.clone())
    for key in [("agents", "params", "linear", "logits"), ("agents", "state_value"), ("agents", "hidden")]:
        assert low[key].dtype == torch.float32, key
        assert torch.allclose(low[key], ref[key], atol=0.05, rtol=0.05), key
        assert not torch.equal(low[key], ref[key]), key  # bfloat16 did run
        assert torch.equal(again[key], ref[key]), key  # and float32 is back
    assert all(p.dtype == torch.float32 for p in ac.parameters())
    assert set_precision(ac, "auto", "cpu") == (torch.bfloat16 if bf16_is_fast("cpu") else torch.float32)
    set_precision(ac, "float32", "cpu")
    with pytest.raises(ValueError, match="precision"):
        set_precision(ac, "fp16", "cpu")


@pytest.mark.parametrize("goals", ["flat", "set"])
@pytest.mark.parametrize("bins", [90, 45])
@pytest.mark.parametrize("movers", [0, 2])
@pytest.mark.parametrize("claimed", [True, False])
@pytest.mark.parametrize("preset", ["default", "paper"])
def test_encoder_for_inference_computes_the_same_function(preset, claimed, bins, goals, movers):
    from mrta.eval.export import example_inputs
    from mrta.models.policy import PRESETS, Encoder, WrapPad

    shapes = ObservationShapes(history=3, goals=4, robots=4, lidar_bins=bins, claimed_flags=claimed, movers=movers)
    torch.manual_seed(0)
    enc = Encoder(shapes, PRESETS[preset], goals).eval()
    if goals == "set":  # the zero-initialised null token as after training
        with torch.no_grad():
            enc.goal_tokens.null.normal_(0, 0.5)
    fast = enc.for_inference()
    x = list(example_inputs(shapes, (64,)))
    x[4] = torch.rand(64, 4) < 0.7  # some goals and robots masked
    x[5] = torch.rand(64, 3) < 0.7
    if not claimed:
        del x[6]  # goal_claimed: not an input of this encoder
    with torch.no_grad():
        want, got = enc(*x), fast(*x)
    assert torch.allclose(got, want, atol=1e-5, rtol=1e-4)
    convs = [m for m in fast.lidar if isinstance(m, torch.nn.Conv1d)]
    assert not torch.equal(convs[0].weight, enc.lidar[0].weight)  # the scale went into the weights
    assert fast.lidar_scale is None and fast.feature_scale is None and fast.time_scale is None
    assert fast.mover_scale is None
    assert all(m.padding_mode == "zeros" and m.padding == (0,) for m in convs)  # no Pad(mode="wrap") in ONNX
    assert any(isinstance(m, WrapPad) for m in fast.lidar) == (enc.input_pad == 0)
    assert not any(isinstance(m, torch.nn.AdaptiveMaxPool1d) for m in fast.lidar)  # ONNX has none
    assert enc.lidar_scale is not None  # the original is untouched


def test_lidar_max_pool_takes_the_same_values_with_and_without_autograd():
    from mrta.models.policy import LidarMaxPool

    pool = LidarMaxPool(23, 4)
    x = torch.randn(5, 3, 23, requires_grad=True)
    with_grad = pool(x)
    with torch.no_grad():
        without = pool(x)
    assert torch.equal(with_grad, torch.nn.functional.adaptive_max_pool1d(x, 4))
    assert torch.equal(without, with_grad.detach())
    (g,) = torch.autograd.grad(with_grad.sum(), x)
    assert g.sum().item() == 5 * 3 * 4  # one unit of gradient per window maximum


def _goal_inputs(seed: int, n: int = 32):
    from mrta.eval.export import example_inputs

    shapes = ObservationShapes(history=2, goals=4, robots=4, lidar_bins=90, claimed_flags=True)
    torch.manual_seed(seed)
    x = list(example_inputs(shapes, (n,)))
    x[0], x[1] = torch.randn_like(x[0]), torch.randn_like(x[1])  # goals [n, H, 4, G], others [n, H, R-1, 4, G]
    x[4] = torch.rand(n, 4) < 0.7  # goal mask
    x[4][:3] = False  # robots without a valid goal (the null token alone)
    x[6] = (torch.rand(n, 4) < 0.5).float()
    return shapes, x


@pytest.mark.parametrize("goals", ["flat", "set"])
def test_only_the_set_goal_encoder_ignores_the_goal_order(goals):
    from mrta.models.policy import PRESETS, Encoder

    shapes, x = _goal_inputs(0)
    torch.manual_seed(1)
    enc = Encoder(shapes, PRESETS["default"], goals).eval()
    with torch.no_grad():
        for prm in enc.parameters():
            prm.add_(0.1 * torch.randn_like(prm))
    perm = torch.tensor([2, 0, 3, 1])
    y = [x[0][..., perm], x[1][..., perm], x[2], x[3], x[4][..., perm], x[5], x[6][..., perm]]
    masked = list(x)
    masked[0] = torch.where(x[4][:, None, None, :], x[0], 1e3)  # what masked goal slots hold cannot matter
    masked[6] = torch.where(x[4], x[6], 1.0)
    with torch.no_grad():
        ref, permuted, junk = enc(*x), enc(*y), enc(*masked)
    assert torch.isfinite(ref).all()
    assert torch.allclose(junk, ref, atol=1e-5)
    assert torch.allclose(permuted, ref, atol=1e-5) == (goals == "set")


@pytest.mark.parametrize("goals", ["flat", "set"])
@pytest.mark.parametrize("added", ["movers", "assignment"])
def test_warm_start_adds_an_input_without_changing_the_policy(goals, added):
    from dataclasses import replace

    from mrta.eval.export import example_inputs
    from mrta.models.policy import warm_start

    old = ObservationShapes(history=1, goals=4, robots=4, lidar_bins=90, claimed_flags=True)
    new = replace(old, movers=2) if added == "movers" else replace(old, assignment=True)
    extra = 2 if added == "movers" else 1  # the inputs the old network does not read
    torch.manual_seed(0)
    trained = make_actor_critic(old, goals=goals)
    torch.manual_seed(1)
    fresh = make_actor_critic(new, goals=goals)
    mover_layer = encoder_of(fresh).movers[0].weight.clone() if added == "movers" else None
    fresh.load_state_dict(warm_start(fresh, trained.state_dict(), old))
    x = example_inputs(new, (32,))
    x = tuple(torch.randn_like(v) if v.is_floating_point() and i != 2 else v for i, v in enumerate(x))
    with torch.no_grad():
        want, got = encoder_of(trained)(*x[:-extra]), encoder_of(fresh)(*x)
    assert torch.allclose(got, want, atol=1e-5)
    if mover_layer is not None:
        assert torch.equal(encoder_of(fresh).movers[0].weight, mover_layer)  # kept its initialisation
    widened = "trunk.0.weight" if added == "movers" else ("goals.0.weight" if goals == "flat" else "embed.weight")
    for name, p in trained.state_dict().items():  # everything else is the trained network's
        if widened not in name:
            assert torch.equal(fresh.state_dict()[name], p), name
    assert warm_start(fresh, fresh.state_dict(), new) is not None  # same shapes: the weights as they are
    with pytest.raises(ValueError, match="differ beyond added"):
        warm_start(fresh, trained.state_dict(), replace(old, lidar_bins=45))
    with pytest.raises(ValueError, match="differ beyond added"):
        warm_start(trained, fresh.state_dict(), new)  # removing an input: not a warm start
