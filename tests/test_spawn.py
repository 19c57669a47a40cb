import torch
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from mrta.envs import make_env
from mrta.envs.geometry import box_sdf, circle_sdf, masked_min, wall_gap


def check_layout(env):
    w, s = env.world, env.spec
    r, sp = s.robots.radius, s.spawn
    pos, act = w.robot_pos, w.robot_active
    assert (act.sum(-1) == s.robots.count).all() and (w.goal_active.sum(-1) == s.goals.count).all()
    assert (w.circ_active.sum(-1) == s.static_obstacles.circles).all()
    assert (w.box_active.sum(-1) == s.static_obstacles.boxes).all()
    static = torch.minimum(
        masked_min(box_sdf(pos, w.box_pos, w.box_half, w.box_yaw)[0], w.box_active.unsqueeze(1)),
        masked_min(circle_sdf(pos, w.circ_pos, w.circ_r)[0], w.circ_active.unsqueeze(1)),
    )
    free = torch.minimum(static, wall_gap(pos, w.arena_size))
    assert (free[act] >= r + sp.robot_clearance - 1e-5).all()
    dr = (pos.unsqueeze(2) - pos.unsqueeze(1)).norm(dim=-1)
    pair = act.unsqueeze(1) & act.unsqueeze(2) & ~torch.eye(env.R, dtype=torch.bool)
    assert (dr[pair] >= 2 * r + sp.robot_clearance - 1e-5).all()
    dm = masked_min(circle_sdf(pos, w.mov_pos, w.mov_r)[0], w.mov_active.unsqueeze(1))
    assert (dm[act] >= r + sp.moving_clearance - 1e-5).all()
    dg = (pos.unsqueeze(2) - w.goal_pos.unsqueeze(1)).norm(dim=-1)
    gmask = act.unsqueeze(-1) & w.goal_active.unsqueeze(1)
    assert (dg[gmask] >= sp.min_robot_goal_distance - 1e-5).all()
    g = w.goal_pos
    gs = torch.minimum(
        masked_min(box_sdf(g, w.box_pos, w.box_half, w.box_yaw)[0], w.box_active.unsqueeze(1)),
        masked_min(circle_sdf(g, w.circ_pos, w.circ_r)[0], w.circ_active.unsqueeze(1)),
    )
    gs = torch.minimum(gs, wall_gap(g, w.arena_size))
    assert (gs[w.goal_active] >= r + sp.goal_clearance - 1e-5).all()
    dgg = (g.unsqueeze(2) - g.unsqueeze(1)).norm(dim=-1)
    gp = w.goal_active.unsqueeze(1) & w.goal_active.unsqueeze(2) & ~torch.eye(env.G, dtype=torch.bool)
    assert (dgg[gp] >= 2 * r + sp.goal_clearance - 1e-5).all()
    # obstacles inside the arena, clear of each other by the configured gap (bounding circles)
    cpos, crad = w.circ_pos, w.circ_r
    inside = wall_gap(cpos, w.arena_size) - crad
    assert (inside[w.circ_active] >= sp.obstacle_gap - 1e-5).all()
    # nothing touches at spawn
    assert not w.robot_contacts()[act].any()


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    seed=st.integers(0, 2**31 - 1),
    robots=st.integers(1, 4),
    circles=st.integers(0, 6),
    boxes=st.integers(0, 6),
    moving=st.integers(0, 2),
)
def test_spawns_keep_every_clearance(seed, robots, circles, boxes, moving):
    env = make_env(
        "full",
        num_envs=16,
        robots={"count": robots},
        goals={"count": robots, "resample": "every_episode"},
        static_obstacles={"circles": circles, "boxes": boxes},
        moving_obstacles={"count": moving},
    )
    env.set_seed(seed)
    for _ in range(3):
        env.reset()
        check_layout(env)


def test_many_partial_resets_of_the_full_scene_stay_valid():
    env = make_env("full", num_envs=32)
    env.set_seed(0)
    env.reset()
    g = torch.Generator().manual_seed(0)
    for _ in range(10):
        mask = torch.rand(32, 1, generator=g) < 0.5
        from tensordict import TensorDict

        env.reset(TensorDict({"_reset": mask}, batch_size=[32]))
        check_layout(env)


def test_moving_obstacle_speeds_are_drawn_from_a_range_every_episode():
    env = make_env("full", num_envs=64, moving_obstacles={"speed": [0.1, 0.3]})
    env.set_seed(0)
    env.reset()
    w = env.world
    speed = w.mov_vel.norm(dim=-1)[w.mov_active]
    assert ((speed >= 0.1 - 1e-6) & (speed <= 0.3 + 1e-6)).all() and speed.std() > 0.03
    env.reset()
    assert not torch.allclose(w.mov_vel.norm(dim=-1)[w.mov_active], speed)  # drawn again
    assert env.spec.substeps == make_env("full", moving_obstacles={"speed": 0.3}).spec.substeps  # sized for the fastest
    one = make_env("full", num_envs=8)
    one.set_seed(0)
    one.reset()
    assert torch.allclose(one.world.mov_vel.norm(dim=-1)[one.world.mov_active], torch.tensor(0.2))
