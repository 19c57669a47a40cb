"""Top-down RGB pictures of one arena (Pillow): walls, obstacles, goals, robots, optional lidar.

``draw(snapshot, env_index)`` takes ``MultiRobotEnv.snapshot()``; ``MultiRobotEnv.render()``
wraps it so torchrl's video tools (``VideoRecorder``) and GIF writers can use the frames.
"""

from __future__ import annotations

import math

import numpy as np
from PIL import Image, ImageDraw

ROBOT_COLOURS = [(31, 119, 180), (255, 127, 14), (44, 160, 44), (214, 39, 40), (148, 103, 189), (140, 86, 75),
                 (227, 119, 194), (127, 127, 127)]
"""One colour per robot slot (matplotlib's tab10), shared by the trajectory plots."""


def robot_colour(r: int) -> tuple[int, int, int]:
    return ROBOT_COLOURS[r % len(ROBOT_COLOURS)]


def draw(snap: dict, env_index: int = 0, *, size: int = 400, lidar: np.ndarray | None = None) -> np.ndarray:
    """``[size, size, 3]`` uint8 picture of arena ``env_index`` (``lidar``: ``[R, beams]`` ranges)."""
    i = env_index
    side = float(snap["arena_size"][i])
    scale = size / side

    def px(p) -> tuple[float, float]:  # world (x right, y up) to image (x right, y down)
        return float(p[0]) * scale, size - float(p[1]) * scale

    img = Image.new("RGB", (size, size), (250, 250, 250))
    d = ImageDraw.Draw(img)
    d.rectangle([0, 0, size - 1, size - 1], outline=(0, 0, 0), width=3)
    for k in np.nonzero(np.asarray(snap["circ_active"][i]))[0]:
        c, r = px(snap["circ_pos"][i, k]), float(snap["circ_r"][i, k]) * scale
        d.ellipse([c[0] - r, c[1] - r, c[0] + r, c[1] + r], fill=(90, 90, 90))
    for k in np.nonzero(np.asarray(snap["box_active"][i]))[0]:
        cx, cy = (float(v) for v in snap["box_pos"][i, k])
        hx, hy = (float(v) for v in snap["box_half"][i, k])
        yaw = float(snap["box_yaw"][i, k])
        cs, sn = math.cos(yaw), math.sin(yaw)
        corners = [px((cx + cs * a - sn * b, cy + sn * a + cs * b)) for a, b in ((hx, hy), (-hx, hy), (-hx, -hy), (hx, -hy))]
        d.polygon(corners, fill=(90, 90, 90))
    for k in np.nonzero(np.asarray(snap["mov_active"][i]))[0]:
        c, r = px(snap["mov_pos"][i, k]), float(snap["mov_r"][i, k]) * scale
        d.ellipse([c[0] - r, c[1] - r, c[0] + r, c[1] + r], fill=(160, 60, 160))
    owner = np.asarray(snap["goal_owner"][i])
    tol = float(snap["tolerance"][i]) * scale
    for g in np.nonzero(np.asarray(snap["goal_active"][i]))[0]:
        c = px(snap["goal_pos"][i, g])
        colour = robot_colour(int(owner[g])) if owner[g] >= 0 else (200, 170, 0)
        d.ellipse([c[0] - tol, c[1] - tol, c[0] + tol, c[1] + tol], outline=colour, width=2)
        d.line([c[0] - 4, c[1], c[0] + 4, c[1]], fill=colour, width=2)
        d.line([c[0], c[1] - 4, c[0], c[1] + 4], fill=colour, width=2)
    radius = float(snap.get("robot_radius", 0.2)) * scale
    for r in np.nonzero(np.asarray(snap["robot_active"][i]))[0]:
        p, yaw = snap["robot_pos"][i, r], float(snap["robot_yaw"][i, r])
        c = px(p)
        if lidar is not None:
            beams = lidar[r].shape[-1]
            for b in range(0, beams, max(1, beams // 90)):
                a = yaw + 2 * math.pi * b / beams
                e = px((float(p[0]) + float(lidar[r, b]) * math.cos(a), float(p[1]) + float(lidar[r, b]) * math.sin(a)))
                d.line([c, e], fill=(255, 200, 200), width=1)
        d.ellipse([c[0] - radius, c[1] - radius, c[0] + radius, c[1] + radius], fill=robot_colour(int(r)),
                  outline=(0, 0, 0) if not bool(snap["robot_done"][i, r]) else (0, 200, 0), width=2)
        d.line([c, (c[0] + radius * math.cos(yaw), c[1] - radius * math.sin(yaw))], fill=(255, 255, 255), width=2)
    d.text((6, 4), f"t = {float(snap['time'][i]):.1f} s", fill=(0, 0, 0))
    return np.asarray(img, dtype=np.uint8)
