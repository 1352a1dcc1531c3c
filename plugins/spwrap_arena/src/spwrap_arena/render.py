"""Top-down pictures of the arena drawn with numpy alone (no pygame, no window).

The image is ``(size, size, 3)`` uint8, row 0 at the top (``y = 3000`` mm), column 0 at
``x = 0``: the grey floor gradient (dark at the centre, as the ground sensors see it), a dark
wall border, the trails of the episode, then the robots as filled discs (predators red, prey
blue) with a white line from the centre along the heading.

Example:
    >>> import numpy as np
    >>> img = render_frame(np.array([[1000.0, 1500.0]]), np.zeros(1), np.array([True]), 64)
    >>> img.shape, img.dtype
    ((64, 64, 3), dtype('uint8'))
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from spwrap_arena.physics import ARENA_SIZE, ROBOT_RADIUS
from spwrap_arena.sensors import FLOOR_SCALE

PREDATOR_COLOUR = np.array([220, 40, 40], dtype=np.uint8)
PREY_COLOUR = np.array([40, 90, 230], dtype=np.uint8)
HEADING_COLOUR = np.array([255, 255, 255], dtype=np.uint8)
WALL_COLOUR = np.array([30, 30, 30], dtype=np.uint8)
#: Trails are the team colour blended this much into the floor.
TRAIL_BLEND = 0.55


@lru_cache(maxsize=8)
def _floor(size: int) -> np.ndarray:
    """The floor and walls of a ``size`` x ``size`` picture (cached; callers copy it)."""
    centres = (np.arange(size) + 0.5) * (ARENA_SIZE / size)
    x = centres[None, :]
    y = centres[::-1, None]
    dist = np.sqrt((x - ARENA_SIZE / 2) ** 2 + (y - ARENA_SIZE / 2) ** 2) / FLOOR_SCALE
    grey = (70.0 + 170.0 * np.clip(dist, 0.0, 1.0)).astype(np.uint8)
    img = np.repeat(grey[..., None], 3, axis=2)
    wall = max(1, size // 150)
    img[:wall] = img[-wall:] = WALL_COLOUR
    img[:, :wall] = img[:, -wall:] = WALL_COLOUR
    img.setflags(write=False)
    return img


def to_pixels(xy: np.ndarray, size: int) -> tuple[np.ndarray, np.ndarray]:
    """Map ``(..., 2)`` arena coordinates (mm) to integer ``(rows, cols)`` of the picture."""
    scale = size / ARENA_SIZE
    cols = np.clip((xy[..., 0] * scale).astype(np.int64), 0, size - 1)
    rows = np.clip(((ARENA_SIZE - xy[..., 1]) * scale).astype(np.int64), 0, size - 1)
    return rows, cols


def render_frame(
    pos: np.ndarray,
    heading: np.ndarray,
    is_predator: np.ndarray,
    size: int = 512,
    trails: np.ndarray | None = None,
) -> np.ndarray:
    """Draw one arena copy.

    Args:
        pos: ``(N, 2)`` robot centres, mm.
        heading: ``(N,)`` headings, rad.
        is_predator: ``(N,)`` bool, picks the colour.
        size: side of the picture in pixels (at least 16).
        trails: optional ``(T, N, 2)`` earlier centres, drawn as thin coloured dots.

    Returns:
        ``(size, size, 3)`` uint8 image.
    """
    size = max(16, int(size))
    img = _floor(size).copy()
    colours = np.where(is_predator[:, None], PREDATOR_COLOUR, PREY_COLOUR)
    if trails is not None and len(trails):
        rows, cols = to_pixels(np.asarray(trails), size)
        for i in range(pos.shape[0]):
            r, c = rows[:, i], cols[:, i]
            blend = (1 - TRAIL_BLEND) * img[r, c] + TRAIL_BLEND * colours[i]
            img[r, c] = blend.astype(np.uint8)
    scale = size / ARENA_SIZE
    radius = max(2.0, ROBOT_RADIUS * scale)
    for i in range(pos.shape[0]):
        _disc(img, pos[i], radius, colours[i], size)
        tip = pos[i] + ROBOT_RADIUS * np.array([np.cos(heading[i]), np.sin(heading[i])])
        line = pos[i] + np.linspace(0.0, 1.0, 16)[:, None] * (tip - pos[i])
        rows, cols = to_pixels(line, size)
        img[rows, cols] = HEADING_COLOUR
    return img


def _disc(
    img: np.ndarray, centre: np.ndarray, radius: float, colour: np.ndarray, size: int
) -> None:
    """Fill a disc of ``radius`` pixels around the arena point ``centre`` in place."""
    scale = size / ARENA_SIZE
    cx = centre[0] * scale
    cy = (ARENA_SIZE - centre[1]) * scale
    r0, r1 = max(0, int(cy - radius)), min(size, int(cy + radius) + 2)
    c0, c1 = max(0, int(cx - radius)), min(size, int(cx + radius) + 2)
    rr = np.arange(r0, r1)[:, None] + 0.5
    cc = np.arange(c0, c1)[None, :] + 0.5
    inside = (rr - cy) ** 2 + (cc - cx) ** 2 <= radius**2
    img[r0:r1, c0:c1][inside] = colour
