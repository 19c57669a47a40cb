"""The simulator's scan tracker (``mrta.envs.tracker.ScanTracker``) for one robot, in numpy: the
moving obstacles the mover shield reads under ``robots.mover_shield_tracks: scan``, from the
robot's own pooled scans, its pose and its teammates' positions. The same steps and constants;
``tests/test_tracker.py`` checks that both give the same tracks. Imports numpy only."""

from __future__ import annotations

import math

import numpy as np

JOIN, PUSH, SPREAD, FREE, GATE, TRACK_GATE = 0.1, 0.9, 0.05, 0.05, 0.05, 0.15
"""Distances (m, ``PUSH`` in radii) of ``mrta.envs.tracker``, where each is documented."""
ALPHA, BETA, COAST, CONFIRM, NEAREST = 0.5, 0.2, 3, 2, 16
"""The tracks' filter gains, periods and candidates kept (``mrta.envs.tracker``)."""


def segments(points: np.ndarray, returns: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Each reading's segment ``[L]`` (the index of its last reading, round the ring) and which
    readings end one."""
    L = len(points)
    joined = returns & np.roll(returns, 1) & (np.linalg.norm(points - np.roll(points, 1, 0), axis=-1) < JOIN)
    ends = ~np.roll(joined, -1)
    if not ends.any():
        return np.full(L, L - 1), ends
    end_idx = np.where(ends, np.arange(L), 3 * L)
    after = np.minimum.accumulate(np.concatenate((end_idx, end_idx + L))[::-1])[::-1][:L]
    return after % L, ends


class ScanTracks:
    """One robot's tracks from its scans (see ``mrta.envs.tracker``)."""

    def __init__(self, radius: float, angles: np.ndarray, range_max: float, dt: float, *, slots: int = 4,
                 window: int = 4, max_speed: float = 0.5, min_speed: float = 0.08) -> None:
        self.radius, self.angles, self.angle0 = radius, np.asarray(angles, np.float64), float(angles[0])
        L = len(self.angles)
        if not np.allclose(np.diff(self.angles), 2 * math.pi / L, atol=1e-5):
            raise ValueError("the scan's bearings must be evenly spaced round the circle")
        self.range_max, self.dt, self.slots, self.window, self.min_speed = range_max, dt, slots, window, min_speed
        self.gate = max_speed * window * dt + GATE
        self.reset()

    def reset(self) -> None:
        """A new episode: nothing is known of the movers."""
        self.ring: list[tuple | None] = [None] * self.window
        """The last ``window`` periods' (pose, yaw, ranges, centres, candidates), oldest at ``head``."""
        self.head = 0
        S = self.slots
        self.pos, self.vel = np.zeros((S, 2)), np.zeros((S, 2))
        self.hits, self.missed, self.alive = np.zeros(S, int), np.zeros(S, int), np.zeros(S, bool)

    def _points(self, pos: np.ndarray, yaw: float, ranges: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        b = yaw + self.angles
        return pos + ranges[:, None] * np.stack((np.cos(b), np.sin(b)), -1), (ranges > 0) & (ranges < self.range_max - 1e-4)

    def _free(self, points: np.ndarray, returns: np.ndarray, old: tuple) -> np.ndarray:
        pos, yaw, ranges = old[:3]
        L = len(ranges)
        rel = points - pos
        rho = np.linalg.norm(rel, axis=-1)
        f = np.remainder(np.arctan2(rel[:, 1], rel[:, 0]) - yaw - self.angle0, 2 * math.pi) * (L / (2 * math.pi))
        lo = np.floor(f).astype(int) % L
        reach = np.where((ranges > 0) & (ranges < self.range_max - 1e-4), ranges, self.range_max)
        return returns & (np.minimum(reach[lo], reach[(lo + 1) % L]) > rho + FREE)

    def _discs(self, points, returns, free, pos) -> tuple[np.ndarray, ...]:
        L = len(points)
        seg, ends = segments(points, returns)
        w = returns.astype(np.float64)
        count = np.bincount(seg, weights=w, minlength=L)
        mean = np.stack([np.bincount(seg, weights=points[:, i] * w, minlength=L) for i in (0, 1)], -1)
        mean = mean / np.maximum(count, 1)[:, None]
        spread = np.zeros(L)
        np.maximum.at(spread, seg, np.linalg.norm(points - mean[seg], axis=-1) * w)
        away = mean - pos
        dist = np.linalg.norm(away, axis=-1)
        centre = mean + PUSH * self.radius * away / np.maximum(dist, 1e-6)[:, None]
        candidate = ends & (count >= 2) & (spread <= 1.2 * self.radius + SPREAD)
        n_free = np.bincount(seg, weights=(free & returns).astype(np.float64), minlength=L)
        return centre, candidate, n_free, dist

    def __call__(self, pos: np.ndarray, yaw: float, ranges: np.ndarray, team: np.ndarray) -> np.ndarray:
        """The reported tracks ``[n, 5]`` (x, y, vx, vy, radius) of the robot at ``pos`` heading
        ``yaw`` from its pooled scan ``ranges`` ``[L]``, leaving out what lies at a robot of
        ``team`` ``[m, 2]`` (the positions of the team's robots, this one's included)."""
        pos, ranges, team = np.asarray(pos, np.float64), np.asarray(ranges, np.float64), np.asarray(team, np.float64)
        old = self.ring[self.head]
        points, returns = self._points(pos, yaw, ranges)
        free = self._free(points, returns, old) if old is not None else np.zeros_like(returns)
        c1, k1, n_free, d1 = self._discs(points, returns, free, pos)
        c2, k2, _, d2 = self._discs(points, free, free, pos)
        candidate = np.concatenate((k1, k2))
        dist = np.where(candidate, np.concatenate((d1, d2)), np.inf)
        near = np.argsort(dist, kind="stable")[:NEAREST]
        near = near[np.isfinite(dist[near])]  # the nearest candidates, nearest first
        centre, dist = np.concatenate((c1, c2))[near], dist[near]
        mate = (np.linalg.norm(centre[:, None] - team[None], axis=-1) < self.radius).any(1)
        candidate = ~mate
        fresh = np.concatenate((k1 & (n_free > 0), k2))[near] & candidate

        pred = self.pos + self.vel * self.dt
        gap = np.linalg.norm(pred[:, None] - centre[None], axis=-1)
        gap = np.where(candidate[None] & self.alive[:, None], gap, np.inf)
        used = np.zeros(len(centre), bool)
        got = np.zeros(self.slots, bool)
        for k in range(self.slots):
            g = np.where(used, np.inf, gap[k])
            j = int(np.argmin(g)) if len(g) else -1  # no candidates: every track coasts
            if j >= 0 and g[j] <= TRACK_GATE:
                got[k], used[j] = True, True
                residual = centre[j] - pred[k]
                self.pos[k], self.vel[k] = pred[k] + ALPHA * residual, self.vel[k] + (BETA / self.dt) * residual
            else:
                self.pos[k] = pred[k]
        self.hits += got
        self.missed = np.where(got, 0, self.missed + 1)
        self.alive &= self.missed <= COAST

        order = np.argsort(np.where(fresh & ~used, dist, np.inf), kind="stable")
        births = [int(i) for i in order if fresh[i] and not used[i]]
        for k, i in zip(np.flatnonzero(~self.alive), births, strict=False):
            v0 = np.zeros(2)
            if old is not None and len(old[3]):
                back = np.where(old[4], np.linalg.norm(centre[i] - old[3], axis=-1), np.inf)
                j = int(np.argmin(back))
                if back[j] <= self.gate:
                    v0 = (centre[i] - old[3][j]) / (self.window * self.dt)
            self.pos[k], self.vel[k], self.hits[k], self.missed[k], self.alive[k] = centre[i], v0, 1, 0, True

        self.ring[self.head] = (pos, yaw, ranges, centre, candidate)
        self.head = (self.head + 1) % self.window
        on = self.alive & (self.hits >= CONFIRM) & (np.linalg.norm(self.vel, axis=-1) >= self.min_speed)
        return np.concatenate((self.pos[on], self.vel[on], np.full((int(on.sum()), 1), self.radius)), 1)
