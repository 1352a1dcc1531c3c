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

from spwrap_arena.physics import ARENA_SIZE, ROBOT_RADIUS, Pairs, clip, pair_offsets, scalar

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
#: ``[sin, -sin]`` of the ring, ``(2, 1, 1, 8)``: ``(cos h, sin h) * cos r - (sin h, cos h) *
#: this`` is ``(cos h cos r - sin h sin r, sin h cos r + cos h sin r)`` bit for bit.
_RING_SIN_SIGNED = np.stack([_RING_SIN, -_RING_SIN])[:, None, None, :]
_SECTOR = np.arange(8, dtype=np.float64)
_SIZE_SCALE = 1.0 / (2.0 * np.arcsin(0.5))
#: Two robots closer than this can see each other with the infrared rays.
_IR_REACH2 = (2 * ROBOT_RADIUS + IR_RANGE) ** 2
#: Columns of the floor values: the four ground sensors, then the centre distance.
_FLOOR = slice(GROUND.start, CENTRE + 1)
# the scalars of the formulas below (see physics.scalar)
_S_ZERO, _S_ONE, _S_EIGHT, _S_TWO = scalar(0.0), scalar(1.0), scalar(8.0), scalar(2.0)
_S_SIZE, _S_RADIUS, _S_CENTRE = scalar(ARENA_SIZE), scalar(ROBOT_RADIUS), scalar(_CENTRE)
_S_PER_IR, _S_PER_SECTOR = scalar(1.0 / IR_RANGE), scalar(4.0 / np.pi)
_S_SIZE_SCALE, _S_GROUND = scalar(_SIZE_SCALE), scalar(GROUND_OFFSET)
_S_PER_FLOOR = scalar(1.0 / FLOOR_SCALE)

# Every function below keeps the arithmetic of the plain formulas in their comments, operation
# for operation (the observations must not change by a bit); what they save is numpy calls
# and temporaries, which is what a step of a small batch costs. Arrays laid out component
# first, ``(2, B, ...)`` for x and y, let one call do both components.


def observe(
    pos: np.ndarray,
    heading: np.ndarray,
    pairs: Pairs,
    n_predators: int,
    time_fraction: np.ndarray,
    offsets: tuple[np.ndarray, np.ndarray] | None = None,
    near: bool | None = None,
) -> np.ndarray:
    """Observations of every robot of every copy.

    Args:
        pos: ``(B, N, 2)`` centres, mm.
        heading: ``(B, N)`` headings, rad.
        pairs: the pair layout of a copy.
        n_predators: robots ``0 .. n_predators - 1`` are predators, the rest prey.
        time_fraction: ``(B,)`` elapsed steps over ``max_cycles``.
        offsets: :func:`~spwrap_arena.physics.pair_offsets` of ``pos`` when the caller has
            them already (computed here otherwise).
        near: whether any two robots of a copy are within infrared reach of each other,
            when the caller knows (found here otherwise).

    Returns:
        ``(B, N, 24)`` float32, laid out as the module docstring says.
    """
    b, n = heading.shape
    if offsets is None:
        offsets = pair_offsets(pos)
    obs = np.empty((b, n, N_OBS), dtype=np.float32)
    # The 8 ring directions of every robot, (2, B, N, 8): cos/sin of heading + ring angle by
    # rotation, two trig calls on (B, N) only.
    #   ux = cos h * cos r - sin h * sin r,  uy = sin h * cos r + cos h * sin r
    trig = np.empty((2, b, n))
    np.cos(heading, out=trig[0])
    np.sin(heading, out=trig[1])
    u = trig[..., None] * _RING_COS
    u -= trig[::-1, ..., None] * _RING_SIN_SIGNED
    centres = pos.transpose(2, 0, 1)[..., None]  # (2, B, N, 1)

    _infrared(centres, u, pairs, offsets, near, obs)
    _camera(offsets, heading, n_predators, obs)
    _floor(centres, u, obs)
    obs[..., TIME] = time_fraction[:, None]
    obs[..., BIAS] = 1.0
    return obs


@np.errstate(divide="ignore")  # a ray along a wall: x / 0 = inf, as meant
def _infrared(
    centres: np.ndarray,
    u: np.ndarray,
    pairs: Pairs,
    offsets: tuple[np.ndarray, np.ndarray],
    near: bool | None,
    obs: np.ndarray,
) -> None:
    """Ray casts from every centre along the 8 sensor directions to walls and robots; the
    proximity values go to ``obs[..., IR]``.

    Only copies where two robots are close enough to feel each other cast rays at robots.
    """
    # to_x = where(ux > 0, size - x, x) / |ux|, to_y alike; reach = min(to_x, to_y)
    wall = np.where(u > _S_ZERO, _S_SIZE - centres, centres)
    np.divide(wall, np.abs(u), out=wall)
    reach = np.minimum(wall[0], wall[1])
    dxy, d2 = offsets
    close = pairs.pick(d2) < _IR_REACH2 if near is None or near else None
    if close is not None and np.count_nonzero(close):
        rows = np.flatnonzero(close.any(axis=1))
        dx = dxy[rows, ..., 0]
        dy = dxy[rows, ..., 1]
        rx = u[0][rows]
        ry = u[1][rows]
        # Ray p + t u against the circle of robot j: t = b - sqrt(b^2 - |m|^2 + R^2), with
        # m = c_j - p and b = m . u. The robot itself has m = 0, so b = 0: left out by b > 0.
        along = dx[:, :, None, :] * rx[..., None] + dy[:, :, None, :] * ry[..., None]
        disc = along * along - (d2[rows] - ROBOT_RADIUS**2)[:, :, None, :]
        hit = (disc >= 0.0) & (along > 0.0)
        t = np.where(hit, along - np.sqrt(np.maximum(disc, 0.0)), np.inf)
        reach[rows] = np.minimum(reach[rows], t.min(axis=-1))
    # clip(1 - (reach - R) / range, 0, 1)
    reach -= _S_RADIUS
    reach *= _S_PER_IR
    np.subtract(_S_ONE, reach, out=reach)
    obs[..., IR] = clip(reach, _S_ZERO, _S_ONE)


def _camera(
    offsets: tuple[np.ndarray, np.ndarray], heading: np.ndarray, n_predators: int, obs: np.ndarray
) -> None:
    """Write the camera activations and the nearest opponent's angular size into ``obs``.

    Each team looks at the other one only: predators at the ``(B, P, Q)`` offsets to the prey,
    prey at the same offsets negated and transposed. Teams of one size look in one pass.
    """
    dxy, d2 = offsets
    b, n = heading.shape
    p = n_predators
    q = n - p
    ahead = dxy[:, :p, p:].transpose(3, 0, 1, 2)  # (2, B, P, Q): prey - predator
    dist2 = d2[:, :p, p:]
    if p == q:
        views = np.empty((2, b, n, q))
        views[:, :, :p] = ahead
        np.negative(ahead.transpose(0, 1, 3, 2), out=views[:, :, p:])
        views2 = np.empty((b, n, q))
        views2[:, :p] = dist2
        views2[:, p:] = dist2.transpose(0, 2, 1)
        _look(views, views2, heading, obs)
    else:
        _look(np.ascontiguousarray(ahead), dist2, heading[:, :p], obs[:, :p])
        _look(-ahead.transpose(0, 1, 3, 2), dist2.transpose(0, 2, 1), heading[:, p:], obs[:, p:])


def _look(v: np.ndarray, v2: np.ndarray, heading: np.ndarray, obs: np.ndarray) -> None:
    """One team's camera: ``v`` the ``(2, B, K, J)`` offsets of the ``J`` robots that each of
    ``K`` robots sees, ``v2`` their squared lengths; writes ``obs[..., CAMERA]`` and
    ``obs[..., SIZE]`` of the ``K`` robots."""
    # sector = ((atan2(vy, vx) - h) * 4 / pi) % 8
    sector = np.arctan2(v[1], v[0])
    sector -= heading[..., None]
    sector *= _S_PER_SECTOR
    np.remainder(sector, _S_EIGHT, out=sector)
    # gap = |sector - k|, gap = min(gap, 8 - gap), act = max(1 - gap, 0); best over j
    gap = sector[..., None] - _SECTOR
    np.abs(gap, out=gap)
    np.minimum(gap, _S_EIGHT - gap, out=gap)
    np.subtract(_S_ONE, gap, out=gap)
    np.maximum(gap, _S_ZERO, out=gap)
    single = v2.shape[2] == 1
    obs[..., CAMERA] = gap[:, :, 0] if single else gap.max(axis=2)
    # size = min(2 asin(min(R / sqrt(nearest), 1)) * scale, 1)
    nearest = v2[:, :, 0] if single else v2.min(axis=2)
    ratio = np.sqrt(nearest)
    np.divide(_S_RADIUS, ratio, out=ratio)
    np.minimum(ratio, _S_ONE, out=ratio)
    size = np.arcsin(ratio)
    size *= _S_TWO
    size *= _S_SIZE_SCALE
    obs[..., SIZE] = np.minimum(size, _S_ONE)


def _floor(centres: np.ndarray, u: np.ndarray, obs: np.ndarray) -> None:
    """The ground sensors' grey levels and the centre's distance to the arena centre.

    Ground: ``min(sqrt(gx^2 + gy^2) / scale, 1)`` with ``gx = x + 60 ux - 1500`` at the
    sensor slots; centre: ``sqrt(cx^2 + cy^2) / scale`` with ``cx = x - 1500``, always below 1
    (a centre stays 85 mm inside the walls), so the same ``min`` leaves it as it is.
    """
    b, n = u.shape[1:3]
    g = np.empty((2, b, n, 5))
    np.multiply(u[..., 1::2], _S_GROUND, out=g[..., :4])
    np.add(centres, g[..., :4], out=g[..., :4])
    g[..., 4] = centres[..., 0]
    g -= _S_CENTRE
    g *= g
    dist = g[0] + g[1]
    np.sqrt(dist, out=dist)
    dist *= _S_PER_FLOOR
    obs[..., _FLOOR] = np.minimum(dist, _S_ONE)
