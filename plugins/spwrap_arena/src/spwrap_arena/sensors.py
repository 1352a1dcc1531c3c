"""Sensors of the arena robots: the 24 observations of every robot of every copy at once.

Layout of one robot's observation (float32, every value in ``[0, 1]``); angles are relative
to the robot's heading, counter-clockwise positive, so index ``k`` of a ring looks at
``k * 45`` degrees (0 ahead, 2 to the left, 4 behind, 6 to the right):

====== ============================================================================
index  meaning
====== ============================================================================
0-7    infrared proximity, ray ``k`` at ``k * 45`` deg: ``1 - gap / 100 mm`` clipped to
       ``[0, 1]``, ``gap`` the distance from the body surface to the nearest wall or
       robot along the ray (1 at contact, 0 at 100 mm or farther)
8-15   camera, 8 sectors of 45 deg, sector ``k`` centred at ``k * 45`` deg; it sees the
       robots of the other team: a robot at bearing ``b`` activates unit ``k`` with
       ``max(0, 1 - |b - k * 45 deg| / 45 deg)``, so the unit of the sector holding the
       robot reads ``>= 0.5`` (1 at the sector's centre) and its neighbour on the robot's
       side reads the rest; with several opponents each unit takes the largest value
16     angular size of the nearest opponent, ``2 asin(R / d) / 60 deg`` (1 at contact)
17-20  ground sensors under the body, 60 mm from the centre at 45, 135, 225, 315 deg: the
       floor's grey level, ``distance to the arena centre / 2121 mm`` (0 black at the centre,
       1 white in the corners)
21     distance of the robot's centre to the arena centre, same scale as 17-20
22     elapsed time, ``step / max_cycles``
23     bias, always 1
====== ============================================================================
"""

from __future__ import annotations

import numpy as np

from spwrap_arena.physics import ARENA_SIZE, ROBOT_RADIUS, Pairs, pair_offsets

N_OBS = 24
#: Infrared range beyond the body surface, mm.
IR_RANGE = 100.0
#: Distance of the ground sensors from the body centre, mm.
GROUND_OFFSET = 60.0
#: Angles of the infrared rays and of the camera sector centres, rad.
RING = np.arange(8) * (np.pi / 4)
#: Indices of :data:`RING` where the ground sensors sit (45, 135, 225, 315 deg).
GROUND_SLOTS = np.array([1, 3, 5, 7])
#: Scale of the floor gradient: centre-to-corner distance, mm.
FLOOR_SCALE = ARENA_SIZE / np.sqrt(2.0)

IR = slice(0, 8)
CAMERA = slice(8, 16)
SIZE = 16
GROUND = slice(17, 21)
CENTRE = 21
TIME = 22
BIAS = 23

_CENTRE = ARENA_SIZE / 2
_RING_COS = np.cos(RING)
_RING_SIN = np.sin(RING)
_SECTOR = np.arange(8, dtype=np.float64)
_SIZE_SCALE = 1.0 / (2.0 * np.arcsin(0.5))
#: Two robots closer than this can see each other with the infrared rays.
_IR_REACH2 = (2 * ROBOT_RADIUS + IR_RANGE) ** 2


def observe(
    pos: np.ndarray, heading: np.ndarray, pairs: Pairs, n_predators: int, time_fraction: np.ndarray
) -> np.ndarray:
    """Observations of every robot of every copy.

    Args:
        pos: ``(B, N, 2)`` centres, mm.
        heading: ``(B, N)`` headings, rad.
        pairs: the pair layout of a copy.
        n_predators: robots ``0 .. n_predators - 1`` are predators, the rest prey.
        time_fraction: ``(B,)`` elapsed steps over ``max_cycles``.

    Returns:
        ``(B, N, 24)`` float32, laid out as the module docstring says.
    """
    b, n = heading.shape
    obs = np.empty((b, n, N_OBS), dtype=np.float32)
    x = pos[..., 0:1]
    y = pos[..., 1:2]
    # cos/sin of heading + ring angle by rotation: two trig calls on (B, N) only.
    ch = np.cos(heading)[..., None]
    sh = np.sin(heading)[..., None]
    ux = ch * _RING_COS - sh * _RING_SIN
    uy = sh * _RING_COS + ch * _RING_SIN

    obs[..., IR] = _infrared(pos, x, y, ux, uy, pairs)
    _camera(pos, heading, n_predators, obs)

    gx = x + GROUND_OFFSET * ux[..., 1::2] - _CENTRE
    gy = y + GROUND_OFFSET * uy[..., 1::2] - _CENTRE
    obs[..., GROUND] = np.minimum(np.sqrt(gx * gx + gy * gy) * (1.0 / FLOOR_SCALE), 1.0)
    cx = pos[..., 0] - _CENTRE
    cy = pos[..., 1] - _CENTRE
    obs[..., CENTRE] = np.sqrt(cx * cx + cy * cy) * (1.0 / FLOOR_SCALE)
    obs[..., TIME] = time_fraction[:, None]
    obs[..., BIAS] = 1.0
    return obs


def _infrared(
    pos: np.ndarray, x: np.ndarray, y: np.ndarray, ux: np.ndarray, uy: np.ndarray, pairs: Pairs
) -> np.ndarray:
    """Ray casts from every centre along the 8 sensor directions to walls and robots.

    Only copies where two robots are close enough to feel each other cast rays at robots.

    Returns:
        ``(B, N, 8)`` proximity values.
    """
    with np.errstate(divide="ignore"):
        to_x = np.where(ux > 0, ARENA_SIZE - x, x) / np.abs(ux)
        to_y = np.where(uy > 0, ARENA_SIZE - y, y) / np.abs(uy)
    reach = np.minimum(to_x, to_y)
    near = pairs.distances2(pos) < _IR_REACH2
    if near.any():
        rows = np.flatnonzero(near.any(axis=1))
        dx, dy, d2 = pair_offsets(pos[rows])
        rx = ux[rows]
        ry = uy[rows]
        # Ray p + t u against the circle of robot j: t = b - sqrt(b^2 - |m|^2 + R^2), with
        # m = c_j - p and b = m . u. The robot itself has m = 0, so b = 0: left out by b > 0.
        along = dx[:, :, None, :] * rx[..., None] + dy[:, :, None, :] * ry[..., None]
        disc = along * along - (d2 - ROBOT_RADIUS**2)[:, :, None, :]
        hit = (disc >= 0.0) & (along > 0.0)
        t = np.where(hit, along - np.sqrt(np.maximum(disc, 0.0)), np.inf)
        reach[rows] = np.minimum(reach[rows], t.min(axis=-1))
    return np.clip(1.0 - (reach - ROBOT_RADIUS) * (1.0 / IR_RANGE), 0.0, 1.0)


def _camera(pos: np.ndarray, heading: np.ndarray, n_predators: int, obs: np.ndarray) -> None:
    """Write the camera activations and the nearest opponent's angular size into ``obs``.

    Each team looks at the other one only: predators at ``(B, P, Q)`` offsets to the prey,
    prey at the same offsets negated and transposed.
    """
    px = pos[:, :n_predators, None, 0]
    py = pos[:, :n_predators, None, 1]
    dx = pos[:, None, n_predators:, 0] - px
    dy = pos[:, None, n_predators:, 1] - py
    d2 = dx * dx + dy * dy
    views = (
        (slice(0, n_predators), dx, dy, d2),
        (
            slice(n_predators, None),
            -dx.transpose(0, 2, 1),
            -dy.transpose(0, 2, 1),
            d2.transpose(0, 2, 1),
        ),
    )
    for who, vx, vy, v2 in views:
        bearing = np.arctan2(vy, vx) - heading[:, who, None]
        sector = (bearing * (4.0 / np.pi)) % 8.0
        gap = np.abs(sector[..., None] - _SECTOR)
        gap = np.minimum(gap, 8.0 - gap)
        act = np.maximum(1.0 - gap, 0.0)
        best = act[:, :, 0]
        nearest = v2[:, :, 0]
        for j in range(1, act.shape[2]):
            best = np.maximum(best, act[:, :, j])
            nearest = np.minimum(nearest, v2[:, :, j])
        obs[:, who, CAMERA] = best
        ratio = np.minimum(ROBOT_RADIUS / np.sqrt(nearest), 1.0)
        obs[:, who, SIZE] = np.minimum(2.0 * np.arcsin(ratio) * _SIZE_SCALE, 1.0)
