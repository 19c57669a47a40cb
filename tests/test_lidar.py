import math

import pytest
import torch
from conftest import empty_env, place


def scan(env, b=0, r=0):
    return env.world.lidar()[b, r]


def beam(deg):
    return int(round(deg)) % 360


def test_circle_at_known_distance_and_bearing():
    env = empty_env()
    place(env, robots=[(1.0, 2.5, 0.0)], goals=[(4.5, 4.5)], circle=(2.5, 2.5, 0.3))
    s = scan(env)
    d, r = 1.5, 0.3
    for deg in range(-11, 12):
        a = math.radians(deg)
        expected = d * math.cos(a) - math.sqrt(r * r - (d * math.sin(a)) ** 2)
        assert s[beam(deg)].item() == pytest.approx(expected, abs=1e-4), deg
    # just outside the circle's angular half-width asin(0.3 / 1.5) = 11.5 deg: the east wall,
    # 4.1 m away, clipped to the 3.5 m range
    assert s[beam(13)].item() == pytest.approx(3.5)
    assert s[beam(60)].item() == pytest.approx(2.5 / math.sin(math.radians(60)), abs=1e-4)
    assert s[beam(180)].item() == pytest.approx(1.0, abs=1e-5)  # west wall behind
    assert s[beam(90)].item() == pytest.approx(2.5, abs=1e-5)  # north wall on the left


def test_beams_rotate_with_the_robot():
    env = empty_env()
    place(env, robots=[(1.0, 1.0, math.pi / 2)], goals=[(4.5, 4.5)], circle=(1.0, 3.0, 0.5))
    s = scan(env)
    assert s[0].item() == pytest.approx(1.5, abs=1e-5)  # straight ahead is +y
    assert s[beam(90)].item() == pytest.approx(1.0, abs=1e-5)  # left is -x: the west wall


def test_axis_aligned_and_rotated_boxes():
    env = empty_env()
    place(env, robots=[(1.0, 2.5, 0.0)], goals=[(4.5, 4.5)], box=(3.0, 2.5, 0.5, 0.5, 0.0))
    s = scan(env)
    for deg in range(-15, 16):
        assert s[beam(deg)].item() == pytest.approx(1.5 / math.cos(math.radians(deg)), abs=1e-4)
    place(env, robots=[(1.0, 2.5, 0.0)], goals=[(4.5, 4.5)], box=(3.0, 2.5, 0.5, 0.5, math.pi / 4))
    assert scan(env)[0].item() == pytest.approx(2.0 - 0.5 * math.sqrt(2), abs=1e-4)  # the corner


def test_range_is_clipped_and_other_robots_are_seen():
    env = empty_env(robots={"count": 2}, goals={"count": 2})
    place(env, robots=[(0.5, 0.5, 0.0), (2.0, 0.5, math.pi)], goals=[(4.5, 4.5), (4.0, 4.5)])
    s0, s1 = scan(env, r=0), scan(env, r=1)
    assert s0[45].item() == pytest.approx(3.5)  # towards the far corner, 5.66 m away
    assert s0[0].item() == pytest.approx(1.5 - 0.2, abs=1e-5)  # robot 1's body
    assert s1[0].item() == pytest.approx(1.5 - 0.2, abs=1e-5)  # and robot 0's, seen back
    assert s1[180].item() == pytest.approx(3.0, abs=1e-5)  # not its own body: the east wall


def test_inactive_robot_is_invisible():
    env = empty_env(robots={"count": 2}, goals={"count": 2})
    place(env, robots=[(0.5, 0.5, 0.0)], goals=[(4.5, 4.5)])
    env.world.robot_pos[0, 1] = torch.tensor([2.0, 0.5])  # an inactive slot right in front
    assert scan(env)[0].item() == pytest.approx(3.5)  # the wall 4.5 m away, clipped


def test_observation_pools_clamps_and_adds_noise():
    env = empty_env(observation={"lidar_bins": 90})
    obs = place(env, robots=[(1.0, 2.5, 0.0)], goals=[(4.5, 4.5)], circle=(2.5, 2.5, 0.3))
    raw = env.world.lidar()[0, 0]
    lid = obs["agents", "observation", "lidar"][0, 0, 0]  # newest frame: [2, 90]
    assert lid.shape == (2, 90)
    assert torch.allclose(lid[0], raw.view(90, 4).amin(-1))
    assert torch.all(lid[1] == 0)  # no derivative on the first frame
    noisy = empty_env(lidar={"noise_std": 0.05})
    o = place(noisy, robots=[(1.0, 2.5, 0.0)], goals=[(4.5, 4.5)])
    reading = o["agents", "observation", "lidar"][0, 0, 0, 0]
    clean = noisy.world.lidar()[0, 0]
    assert 0.03 < (reading - clean).std().item() < 0.07
    assert reading.min().item() >= 0.12 and reading.max().item() <= 3.5


def test_compiled_lidar_matches_eager():
    """The kernels the world compiles (with its inductor options) read what the eager code reads."""
    from mrta.envs import make_env
    from mrta.envs.lidar import beam_kernel

    full = make_env("full", num_envs=8, sim={"compile": True})
    full.set_seed(3)
    full.reset()
    w = full.world
    compiled = w.lidar()
    subset = w.lidar(torch.tensor([1, 5]))
    w.backend._kernel = w.backend._kernel_subset = beam_kernel
    eager = w.lidar()
    assert torch.allclose(subset, eager[[1, 5]], atol=1e-4)
    assert torch.allclose(compiled, eager, atol=1e-4)


def test_opposite_beams_read_what_a_cast_of_every_beam_reads():
    """``Beams.full_circle`` makes beam ``k + N/2`` the exact opposite of beam ``k``, and the
    kernel reads the second half of a scan off the first half's numbers: to the bit what casting
    every beam on its own reads, for robots outside and inside discs and boxes, facing any wall."""
    from mrta.envs.lidar import Beams, Boxes, Circles, cast_rays

    g = torch.Generator().manual_seed(0)

    def rand(*shape):
        return torch.rand(*shape, generator=g)

    B, R, K, S = 64, 3, 5, 4
    origin, yaw = 0.2 + 4.6 * rand(B, R, 2), (2 * rand(B, R) - 1) * math.pi
    circles = Circles(5 * rand(B, K, 2), 0.1 + 0.6 * rand(B, K), rand(B, R, K) > 0.2)
    boxes = Boxes(5 * rand(B, S, 2), 0.1 + 0.5 * rand(B, S, 2), math.pi * rand(B, S), rand(B, S) > 0.2)
    circles.center[:8, 0], circles.visible[:8, 0, 0] = origin[:8, 0], True  # robot 0 inside disc 0
    boxes.center[8:16, 0], boxes.visible[8:16, 0] = origin[8:16, 1], True  # robot 1 inside box 0
    active = rand(B, R) > 0.1
    active[:16, :2] = True
    size = torch.full((B,), 5.0)
    for n in (360, 36, 7):
        beams = Beams.full_circle(n, 0.12, 3.5)
        assert beams.antipodal == (n % 2 == 0)
        if beams.antipodal:
            assert torch.equal(beams.cos[n // 2:], -beams.cos[: n // 2]) and torch.equal(beams.sin[n // 2:], -beams.sin[: n // 2])
        paired = cast_rays(origin, yaw, circles, boxes, active, size, beams)
        every = cast_rays(origin, yaw, circles, boxes, active, size, beams._replace(antipodal=False))
        assert paired.shape == (B, R, n) and torch.equal(paired, every), n
        assert (paired[:8, 0] == 0.12).all() and (paired[8:16, 1] == 0.12).all()  # inside reads range_min
        hits = (paired[active] < 3.5) & (paired[active] > 0.12)
        assert hits.float().mean() > 0.3  # shapes and walls in view, not only clipped readings


def test_sim_compile_auto_compiles_large_batches_and_falls_back_to_eager(monkeypatch):
    """``sim.compile: auto`` (the scenario default): compiled from AUTO_COMPILE_MIN_ENVS arenas,
    eager below; a compiler that fails gives one warning and the same numbers eagerly."""
    from mrta.envs import compiling as sim
    from mrta.envs import make_env

    monkeypatch.delenv("MRTA_SIM_COMPILE", raising=False)
    assert sim.compile_mode("auto", sim.AUTO_COMPILE_MIN_ENVS) == "auto"
    assert sim.compile_mode("auto", sim.AUTO_COMPILE_MIN_ENVS - 1) is False
    assert sim.compile_mode(True, 1) is True and sim.compile_mode(False, 1024) is False
    monkeypatch.setenv("MRTA_SIM_COMPILE", "0")
    assert sim.compile_mode("auto", 1024) is False
    monkeypatch.delenv("MRTA_SIM_COMPILE")

    def broken_compile(fn, **options):
        def run(*args, **kwargs):
            raise RuntimeError("InductorError: no working C++ compiler found\ndetails")
        return run

    monkeypatch.setattr(sim.torch, "compile", broken_compile)
    env = make_env("full", num_envs=sim.AUTO_COMPILE_MIN_ENVS)
    assert env.spec.sim.compile == "auto"
    eager = make_env("full", num_envs=sim.AUTO_COMPILE_MIN_ENVS, sim={"compile": False})
    for e in (env, eager):
        e.set_seed(3)
    with pytest.warns(RuntimeWarning, match="torch.compile of beam_kernel failed .*no working C.. compiler") as record:
        td = env.reset()
    assert torch.equal(td["agents", "observation", "lidar"], eager.reset()["agents", "observation", "lidar"])
    n = len(record)
    env.reset()  # already eager: no more warnings for this kernel
    assert sum("beam_kernel" in str(w.message) for w in record) == 1 and len(record) == n


def test_unused_slots_cost_nothing_and_change_nothing():
    """The backend casts rays only up to the last used robot and shape slots; the readings equal
    the ray cast over every slot (the unused ones invisible), and unused robots read 0."""
    from mrta.envs import make_env
    from mrta.envs.lidar import Beams, Boxes, Circles, cast_rays

    env = make_env("full", num_envs=6, sim={"compile": False}, robots={"count": 2},
                   static_obstacles={"circles": 3, "boxes": 2}, moving_obstacles={"count": 1})
    env.reset()
    w = env.world
    R = w.R
    visible = torch.cat((w.circ_active, w.mov_active, w.robot_active), 1).unsqueeze(1).expand(-1, R, -1).clone()
    visible[:, :, -R:] &= ~torch.eye(R, dtype=torch.bool)
    circles = Circles(torch.cat((w.circ_pos, w.mov_pos, w.robot_pos), 1),
                      torch.cat((w.circ_r, w.mov_r, torch.full_like(w.robot_pos[..., 0], w.spec.robots.radius)), 1), visible)
    beams = Beams.full_circle(w.spec.lidar.beams, w.spec.lidar.range_min, w.spec.lidar.range_max)
    every_slot = cast_rays(w.robot_pos, w.robot_yaw, circles, Boxes(w.box_pos, w.box_half, w.box_yaw, w.box_active),
                           w.robot_active, w.arena_size, beams)
    assert torch.equal(w.lidar(), every_slot)
    assert torch.equal(w.lidar(torch.tensor([4, 1])), every_slot[[4, 1]])
    assert (w.lidar()[:, 2:] == 0).all() and (w.lidar()[:, :2] > 0).all()


def test_compiled_kernels_keep_compiling_past_dynamos_default_limit():
    """A kernel sees one shape per curriculum occupancy and call kind, more than dynamo's default
    of 8 graphs per function; ``compiled`` keeps compiling them (none falls back to eager) and
    leaves the process-wide limit as it was."""
    from torch._dynamo.utils import counters

    from mrta.envs.compiling import RECOMPILE_LIMIT, compiled

    def kernel(x):
        return (x * 2).sum(-1)

    limit = torch._dynamo.config.recompile_limit
    shapes = range(1, limit + 5)
    assert len(shapes) < RECOMPILE_LIMIT
    for fn, expected in ((compiled(kernel, True, backend="eager", dynamic=False), len(shapes)),
                         (torch.compile(kernel, backend="eager", dynamic=False), limit)):
        torch._dynamo.reset()
        before = counters["stats"]["unique_graphs"]
        for n in shapes:
            assert torch.equal(fn(torch.ones(2, n)), torch.full((2,), 2.0 * n))
        assert counters["stats"]["unique_graphs"] - before == expected
    assert torch._dynamo.config.recompile_limit == limit


def test_cast_rays_names_a_shape_that_does_not_fit():
    from mrta.envs.lidar import Beams, Boxes, Circles, beam_angles, cast_rays

    B, R, K, S = 2, 3, 4, 1
    ang = beam_angles(8)
    circles = Circles(torch.zeros(B, K, 2), torch.ones(B, K), torch.ones(B, K, dtype=torch.bool))  # not per robot
    boxes = Boxes(torch.zeros(B, S, 2), torch.ones(B, S, 2), torch.zeros(B, S), torch.ones(B, S, dtype=torch.bool))
    with pytest.raises(ValueError, match=r"circles.visible has shape \(2, 4\), expected \(2, 3, 4\)"):
        cast_rays(torch.zeros(B, R, 2), torch.zeros(B, R), circles, boxes, torch.ones(B, R, dtype=torch.bool),
                  torch.full((B,), 5.0), Beams(ang.cos(), ang.sin(), 0.1, 3.5))
