"""Spawning: rejection-sampled layouts (static obstacles, goals) and episode starts (moving
obstacles, robots), written into a ``World``'s state tensors for a subset of its arenas.

Every placed entity keeps the scenario's clearances (tests/test_spawn.py). An arena where
something cannot be placed draws its layout again, up to ``Spawner.LAYOUT_TRIES`` times; then
``SpawnError`` names the first entity that did not fit. Random draws come from the world's
generator, in a fixed order, so a seed fixes the episodes on every backend.
"""

from __future__ import annotations

import math

import torch
from torch import Tensor

from mrta.envs.geometry import box_sdf, circle_sdf, masked_min
from mrta.envs.scenario import ScenarioError, ScenarioSpec


class SpawnError(ScenarioError):
    """The arena is too crowded to place every entity with its clearances."""


class Spawner:
    """Places the entities of a stage in some arenas of ``world`` (a ``mrta.envs.sim.World``:
    its state tensors, generator, arena sizes and ``static_gap``)."""

    LAYOUT_TRIES = 8
    """Layouts drawn for an arena whose robots cannot be placed before giving up."""

    def __init__(self, world) -> None:
        self.world = world
        self._failed: str | None = None  # the first entity that did not fit, for SpawnError

    def spawn(self, idx: Tensor, relayout: Tensor, st: ScenarioSpec) -> None:
        """New episodes of stage ``st`` in the arenas ``idx``; ``relayout`` (a subset) also get a
        new layout. An unlucky layout can leave no room for the robots: those arenas draw
        their layout again."""
        todo, lay = idx, relayout
        self._failed = None
        for _ in range(self.LAYOUT_TRIES):
            ok_layout = self.layout(lay, st) if lay.numel() else None
            ok = self.episode(todo, st)
            if ok_layout is not None:
                ok &= ~torch.isin(todo, lay[~ok_layout])
            todo = lay = todo[~ok]
            if todo.numel() == 0:
                return
        raise SpawnError(
            f"could not place {self._failed} in {todo.numel()} of {idx.numel()} arenas in {self.LAYOUT_TRIES} layouts of "
            f"{st.spawn.rounds}x{st.spawn.attempts} candidates per entity: the arena is too crowded for "
            f"the requested counts, sizes and clearances (spawn.*, static_obstacles.*, arena.size)"
        )

    def _uniform(self, n: int, k: int, lo: Tensor, hi: Tensor) -> Tensor:
        """``[n, k, 2]`` points uniform in ``[lo, hi]^2`` (``lo``, ``hi``: ``[n]``)."""
        w = self.world
        u = torch.rand(n, k, 2, generator=w.generator, device=w.device)
        return lo.view(-1, 1, 1) + u * (hi - lo).view(-1, 1, 1)

    def _rand(self, *shape: int) -> Tensor:
        w = self.world
        return torch.rand(*shape, generator=w.generator, device=w.device)

    def _place(self, idx: Tensor, radius: Tensor, gap_fn, sp) -> tuple[Tensor, Tensor]:
        """Rejection-sample one point per environment in ``idx`` with ``gap_fn(p) >= 0``.

        ``radius`` ``[n]`` keeps the point that far from the walls; ``gap_fn`` maps candidates
        ``[m, A, 2]`` and the rows ``[m]`` they belong to, to a slack ``[m, A]``. Returns the
        points ``[n, 2]`` and ``[n]`` whether each one was found (else: the last candidate).
        """
        w = self.world
        n = idx.numel()
        out = torch.zeros(n, 2, device=w.device)
        todo = torch.arange(n, device=w.device)
        side = w.arena_size[idx]
        for _ in range(sp.rounds):
            cand = self._uniform(todo.numel(), sp.attempts, radius[todo], side[todo] - radius[todo])
            ok = gap_fn(cand, todo) >= 0
            first = ok.float().argmax(dim=1)
            found = ok.any(dim=1)
            out[todo] = cand[torch.arange(todo.numel(), device=w.device), first]
            todo = todo[~found]
            if todo.numel() == 0:
                break
        placed = torch.ones(n, dtype=torch.bool, device=w.device)
        placed[todo] = False
        return out, placed

    def _note(self, found: Tensor, what: str) -> Tensor:
        """Remember the first entity that did not fit, for the error message."""
        if self._failed is None and not bool(found.all()):
            self._failed = what
        return found

    def layout(self, idx: Tensor, st: ScenarioSpec) -> Tensor:
        """Static obstacles and goals for the environments ``idx``; ``[n]`` whether all fit."""
        w = self.world
        n, dev = idx.numel(), w.device
        ok = torch.ones(n, dtype=torch.bool, device=dev)
        so, sp, gap = st.static_obstacles, st.spawn, st.spawn.obstacle_gap
        r = st.robots.radius
        # sizes first (slots beyond the stage's count are inactive)
        half = so.box_half_size[0] + self._rand(n, w.S, 2) * (so.box_half_size[1] - so.box_half_size[0])
        byaw = self._rand(n, w.S) * (math.pi if so.rotate_boxes else 0.0)
        crad = so.circle_radius[0] + self._rand(n, w.C) * (so.circle_radius[1] - so.circle_radius[0])
        bact = torch.arange(w.S, device=dev).expand(n, -1) < so.boxes
        cact = torch.arange(w.C, device=dev).expand(n, -1) < so.circles
        bpos, cpos = torch.zeros(n, w.S, 2, device=dev), torch.zeros(n, w.C, 2, device=dev)
        bplaced = torch.zeros(n, w.S, dtype=torch.bool, device=dev)
        cplaced = torch.zeros(n, w.C, dtype=torch.bool, device=dev)

        def obstacle_gap(p: Tensor, rows: Tensor, rad: Tensor) -> Tensor:
            """Free space between a disk of radius ``rad`` at ``p`` and everything placed so far."""
            g_box = masked_min(box_sdf(p, bpos[rows], half[rows], byaw[rows])[0], bplaced[rows].unsqueeze(1))
            g_circ = masked_min(circle_sdf(p, cpos[rows], crad[rows])[0], cplaced[rows].unsqueeze(1))
            return torch.minimum(g_box, g_circ) - rad.view(-1, 1)

        for j in range(w.S):
            rows = bact[:, j].nonzero().squeeze(-1)
            if rows.numel() == 0:
                continue
            bound = half[rows, j].norm(dim=-1)
            p, found = self._place(
                idx[rows], bound + gap, lambda c, t, rows=rows, bound=bound: obstacle_gap(c, rows[t], bound[t]) - gap, sp
            )
            bpos[rows, j], bplaced[rows, j] = p, True
            ok[rows] &= self._note(found, f"rectangle {j}")
        for j in range(w.C):
            rows = cact[:, j].nonzero().squeeze(-1)
            if rows.numel() == 0:
                continue
            rad = crad[rows, j]
            p, found = self._place(idx[rows], rad + gap, lambda c, t, rows=rows, rad=rad: obstacle_gap(c, rows[t], rad[t]) - gap, sp)
            cpos[rows, j], cplaced[rows, j] = p, True
            ok[rows] &= self._note(found, f"cylinder {j}")

        gact = torch.arange(w.G, device=dev).expand(n, -1) < st.goals.count
        gpos = torch.zeros(n, w.G, 2, device=dev)
        gplaced = torch.zeros(n, w.G, dtype=torch.bool, device=dev)
        need = r + sp.goal_clearance
        for j in range(w.G):
            rows = gact[:, j].nonzero().squeeze(-1)
            if rows.numel() == 0:
                continue

            def goal_gap(c: Tensor, t: Tensor, rows: Tensor = rows) -> Tensor:
                rr = rows[t]
                g = obstacle_gap(c, rr, torch.full((t.numel(),), need, device=dev))
                gg = masked_min(circle_sdf(c, gpos[rr], torch.zeros(t.numel(), w.G, device=dev))[0], gplaced[rr].unsqueeze(1))
                return torch.minimum(g, gg - (2 * r + sp.goal_clearance))

            gpos[rows, j], found = self._place(idx[rows], torch.full((rows.numel(),), need, device=dev), goal_gap, sp)
            gplaced[rows, j] = True
            ok[rows] &= self._note(found, f"goal {j}")

        far = torch.full((), -100.0, device=dev)  # inactive shapes are parked far outside
        w.box_pos[idx] = torch.where(bact.unsqueeze(-1), bpos, far)
        w.box_half[idx], w.box_yaw[idx], w.box_active[idx] = half, byaw, bact
        w.circ_pos[idx] = torch.where(cact.unsqueeze(-1), cpos, far)
        w.circ_r[idx], w.circ_active[idx] = crad, cact
        w.goal_pos[idx] = torch.where(gact.unsqueeze(-1), gpos, far)
        w.goal_active[idx] = gact
        return ok

    def _static_gap(self, p: Tensor, envs: Tensor) -> Tensor:
        """Free distance ``[n, A]`` from points to static obstacles and walls in environments ``envs``."""
        w = self.world
        return w.static_gap(p, envs)

    def episode(self, idx: Tensor, st: ScenarioSpec) -> Tensor:
        """Moving obstacles and robots for the environments ``idx`` (layout in place); ``[n]`` whether all fit."""
        w = self.world
        n, dev, sp = idx.numel(), w.device, st.spawn
        ok = torch.ones(n, dtype=torch.bool, device=dev)
        r, mo = st.robots.radius, st.moving_obstacles
        mact = torch.arange(w.M, device=dev).expand(n, -1) < mo.count
        margin = mo.radius + 0.05
        mpos, found = self._disks(
            idx, mo.count, w.M, margin, 2 * mo.radius + 0.05, lambda c, e: self._static_gap(c, e) - margin, sp
        )
        ok &= self._note(found, "the moving obstacles")
        heading = self._rand(n, w.M) * 2 * math.pi
        lo, hi = mo.speed_range
        # a single speed draws no random numbers: the seed's stream, and every later draw, stay as they are
        speed = lo + (hi - lo) * self._rand(n, w.M) if hi > lo else torch.full((n, w.M), lo, device=dev)
        w.mov_pos[idx] = mpos
        w.mov_vel[idx] = torch.stack((heading.cos(), heading.sin()), -1) * (speed * mact).unsqueeze(-1)
        w.mov_r[idx], w.mov_active[idx] = mo.radius, mact
        w.mov_target[idx] = self._uniform(n, w.M, torch.full((n,), 0.5, device=dev), w.arena_size[idx] - 0.5)

        margin = r + sp.robot_clearance

        def robot_free(c: Tensor, e: Tensor) -> Tensor:
            g = self._static_gap(c, e) - margin
            dm = masked_min(circle_sdf(c, w.mov_pos[e], w.mov_r[e])[0], w.mov_active[e].unsqueeze(1))
            g = torch.minimum(g, dm - (r + sp.moving_clearance))
            dg = masked_min((c.unsqueeze(2) - w.goal_pos[e].unsqueeze(1)).norm(dim=-1), w.goal_active[e].unsqueeze(1))
            g = torch.minimum(g, dg - sp.min_robot_goal_distance)
            if sp.max_robot_goal_distance is not None:
                g = torch.minimum(g, sp.max_robot_goal_distance - dg)
            return g

        ract = torch.arange(w.R, device=dev).expand(n, -1) < st.robots.count
        rpos, found = self._disks(idx, st.robots.count, w.R, margin, 2 * r + sp.robot_clearance, robot_free, sp)
        ok &= self._note(found, "the robots")
        w.robot_pos[idx] = rpos
        w.robot_yaw[idx] = (self._rand(n, w.R) * 2 - 1) * math.pi
        w.robot_active[idx] = ract
        w.robot_done[idx] = False
        w.robot_cmd[idx] = 0.0
        w.goal_owner[idx] = -1
        return ok

    def _disks(
        self, idx: Tensor, count: int, slots: int, wall_margin: float, pair_distance: float, free_fn, sp
    ) -> tuple[Tensor, Tensor]:
        """``count`` disks per environment in ``idx``, centres at least ``wall_margin`` from the
        walls and ``pair_distance`` apart: positions ``[n, slots, 2]`` (unused slots far
        outside) and ``[n]`` whether all fit.

        Every disk draws its candidates at once and ``free_fn(candidates [m, A, 2], envs [m])``,
        the expensive slack to everything already in the arena, is evaluated in one pass; only
        the cheap disk-disk distance is resolved disk by disk.
        """
        w = self.world
        n, dev = idx.numel(), w.device
        A = sp.attempts
        out = torch.full((n, slots, 2), -100.0, device=dev)
        placed = torch.zeros(n, dtype=torch.bool, device=dev)
        if count == 0:
            return out, ~placed
        todo = torch.arange(n, device=dev)
        for _ in range(sp.rounds):
            e, m = idx[todo], todo.numel()
            cand = self._uniform(m, count * A, torch.full((m,), wall_margin, device=dev), w.arena_size[e] - wall_margin)
            ok = (free_fn(cand, e) >= 0).view(m, count, A)
            cand = cand.view(m, count, A, 2)
            pos = torch.full((m, slots, 2), -100.0, device=dev)
            good = torch.ones(m, dtype=torch.bool, device=dev)
            rows = torch.arange(m, device=dev)
            for j in range(count):
                okj = ok[:, j]
                if j:
                    near = (cand[:, j].unsqueeze(2) - pos[:, :j].unsqueeze(1)).norm(dim=-1).amin(-1)  # [m, A]
                    okj = okj & (near >= pair_distance)
                pos[:, j] = cand[rows, j, okj.float().argmax(1)]
                good &= okj.any(1)
            out[todo[good]] = pos[good]
            placed[todo[good]] = True
            todo = todo[~good]
            if todo.numel() == 0:
                break
        return out, placed
