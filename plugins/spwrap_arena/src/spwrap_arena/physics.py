"""Physics of the arena: differential-drive kinematics, walls, robot contacts, catches.

Every function works on a batch of arena copies at once: positions are ``(B, N, 2)`` arrays in
millimetres (``x`` right, ``y`` up, origin in the lower-left corner), headings ``(B, N)`` in
radians (0 along +x, counter-clockwise positive, wrapped to ``[-pi, pi)``). ``B`` is the
number of copies, ``N`` the number of robots of one copy. There is no loop over copies.

Facts of the original (evorobotpy2 ``ErPredprey``, MarXbot robots): a 3000 x 3000 mm walled
square, robots of radius 85 mm with a 104 mm wheel axle, a 0.1 s step, a catch when two
centres are closer than 170 mm.

Contacts never tunnel: a step moves a robot at most ``0.1 s x 850 mm/s = 85 mm`` (the speed
limit the parameters enforce), so clamping the centre to ``[R, size - R]`` keeps it inside the
walls, and a robot whose new position overlaps another robot is put back where it was (its
turn is kept). Old positions never overlap, so after at most ``N`` rounds of putting back no
two robots overlap.
"""

from __future__ import annotations

import numpy as np

try:  # the clip ufunc itself: np.clip reaches it through Python layers that cost more
    # than clipping the few dozen values of a small batch (the same ufunc, the same bits)
    from numpy._core.umath import clip  # type: ignore[attr-defined]
except ImportError:  # pragma: no cover - another numpy layout
    clip = np.clip

#: Side of the walled square, mm.
ARENA_SIZE = 3000.0
#: MarXbot body radius, mm.
ROBOT_RADIUS = 85.0
#: Distance between the two wheels, mm.
WHEEL_AXLE = 104.0
#: Duration of one env step, s.
DT = 0.1
#: A predator catches a prey when their centres are closer than this, mm.
CATCH_DISTANCE = 170.0
#: Highest top wheel speed the parameters accept, mm/s (one step then moves at most R).
MAX_SPEED = 850.0

_LOW = ROBOT_RADIUS
_HIGH = ARENA_SIZE - ROBOT_RADIUS
_CONTACT2 = (2.0 * ROBOT_RADIUS) ** 2


def scalar(value: float) -> np.ndarray:
    """``value`` as a 0-d float64 array, for the per-step arithmetic of small batches: a
    Python float operand makes a ufunc call about half again as slow (NumPy 2's weak-scalar
    promotion); on float64 arrays the value and the arithmetic are the same."""
    return np.array(value, dtype=np.float64)


_S_MINUS_ONE, _S_ONE = scalar(-1.0), scalar(1.0)
_S_LOW, _S_HIGH = scalar(_LOW), scalar(_HIGH)
_S_HALF_DT, _S_TURN, _S_HALF = scalar(0.5 * DT), scalar(DT / WHEEL_AXLE), scalar(0.5)
_S_PI, _S_TWO_PI = scalar(np.pi), scalar(2.0 * np.pi)


def wrap_angle(angle: np.ndarray) -> np.ndarray:
    """Wrap angles to ``[-pi, pi)``.

    Example:
        >>> float(wrap_angle(np.array(3 * np.pi / 2)))
        -1.5707963267948966
    """
    return (angle + np.pi) % (2.0 * np.pi) - np.pi


def drive(
    pos: np.ndarray, heading: np.ndarray, wheels: np.ndarray, top_speed: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Move every robot one step with differential-drive kinematics, clamped to the walls.

    The wheel speeds are ``clip(wheels, -1, 1) * top_speed``; the body moves at their mean
    ``v`` and turns at ``omega = (v_right - v_left) / axle``. The step integrates with the
    midpoint heading, which is exact for straight lines and for turning on the spot.

    Args:
        pos: ``(B, N, 2)`` centres, mm.
        heading: ``(B, N)`` headings, rad.
        wheels: ``(B, N, 2)`` actions, ``[left, right]``, nominally in ``[-1, 1]``.
        top_speed: ``(N,)`` top wheel speed of each robot, mm/s, or that broadcast to
            ``(2, B, N)`` (which makes a small batch's step faster).

    Returns:
        The new ``(B, N, 2)`` centres (inside the walls, not yet checked against the other
        robots) and the new ``(B, N)`` headings.
    """
    # (2, B, N): left and right wheel speeds, clip(wheels, -1, 1) * top_speed
    speed = np.empty((2, *heading.shape))
    clip(wheels.transpose(2, 0, 1), _S_MINUS_ONE, _S_ONE, out=speed)
    speed *= top_speed
    left, right = speed
    step = left + right
    step *= _S_HALF_DT  # (left + right) * (0.5 * DT)
    turn = right - left
    turn *= _S_TURN  # (right - left) * (DT / WHEEL_AXLE)
    mid = turn * _S_HALF
    mid += heading  # heading + 0.5 * turn
    # (2, B, N): the cos and sin of the midpoint heading, then the two components of the move
    move = np.empty_like(speed)
    np.cos(mid, out=move[0])
    np.sin(mid, out=move[1])
    move *= step
    new = pos + move.transpose(1, 2, 0)
    clip(new, _S_LOW, _S_HIGH, out=new)
    heading = heading + turn
    heading += _S_PI
    np.remainder(heading, _S_TWO_PI, out=heading)
    heading -= _S_PI
    return new, heading  # wrap_angle(heading + turn), in place


class Pairs:
    """The unordered robot pairs ``i < j`` of one copy, for vectorised contact checks.

    Robots ``0 .. n_predators - 1`` are the predators, the rest the prey.

    Attributes:
        first, second: ``(M,)`` robot indices of the ``M = N (N - 1) / 2`` pairs.
        incidence: ``(M, N)`` float, 1 where a robot belongs to a pair.
        hunt: ``(K,)`` indices of the predator-prey pairs among the ``M``.
    """

    def __init__(self, n_agents: int, n_predators: int) -> None:
        first, second = np.triu_indices(n_agents, k=1)
        self.n_agents = n_agents
        self.first = first
        self.second = second
        self.incidence = np.zeros((len(first), n_agents))
        self.incidence[np.arange(len(first)), first] = 1.0
        self.incidence[np.arange(len(first)), second] = 1.0
        self.hunt = np.flatnonzero((first < n_predators) & (second >= n_predators))
        self._flat = first * n_agents + second

    def pick(self, full: np.ndarray) -> np.ndarray:
        """``(B, M)``: the pair entries ``[:, first, second]`` of a ``(B, N, N)`` array."""
        return full.reshape(len(full), self.n_agents**2).take(self._flat, axis=1)

    def distances2(self, pos: np.ndarray) -> np.ndarray:
        """``(B, M)`` squared centre distances of the pairs of every copy."""
        dx = pos[:, self.first, 0] - pos[:, self.second, 0]
        dy = pos[:, self.first, 1] - pos[:, self.second, 1]
        return dx * dx + dy * dy

    def robots_of(self, pair_mask: np.ndarray) -> np.ndarray:
        """``(B, N)`` bool: the robots that belong to a pair where ``pair_mask`` is true."""
        return (pair_mask.astype(np.float64) @ self.incidence) > 0.0


def pair_offsets(pos: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Offsets and squared distances between all robot pairs of every copy.

    Args:
        pos: ``(B, N, 2)`` centres.

    Returns:
        ``offsets`` ``(B, N, N, 2)`` and ``d2`` ``(B, N, N)``: ``offsets[b, i, j] = pos[b, j] -
        pos[b, i]``, ``d2`` its squared length (``dx * dx + dy * dy``). ``d2[:, i, j]`` for
        ``i < j`` equals :meth:`Pairs.distances2` bit for bit (``Pairs.pick`` takes them).
    """
    offsets = pos[:, None, :, :] - pos[:, :, None, :]
    sq = offsets * offsets
    return offsets, sq[..., 0] + sq[..., 1]


def overlapping(pos: np.ndarray, pairs: Pairs) -> np.ndarray:
    """Which robots overlap another robot of their copy: ``(B, N)`` bool."""
    return pairs.robots_of(pairs.distances2(pos) < _CONTACT2)


def resolve_contacts(old: np.ndarray, new: np.ndarray, pairs: Pairs, d2: np.ndarray) -> np.ndarray:
    """Put back every robot whose new position overlaps another robot.

    Args:
        old: ``(B, N, 2)`` positions before the step; no two of them overlap.
        new: ``(B, N, 2)`` positions after :func:`drive`.
        pairs: the pair layout of a copy.
        d2: ``(B, M)`` squared pair distances at ``new``.

    Returns:
        ``(B, N, 2)`` positions where no two robots overlap (``new`` itself when nothing
        overlaps, else a new array).
    """
    close = d2 < _CONTACT2
    if not close.any():
        return new
    pos = new.copy()
    for _ in range(pos.shape[1]):
        blocked = pairs.robots_of(close)
        pos[blocked] = old[blocked]
        close = pairs.distances2(pos) < _CONTACT2
        if not close.any():
            break
    assert not close.any(), "old positions overlap"
    return pos


def catches(d2: np.ndarray, pairs: Pairs) -> np.ndarray:
    """Which copies have a predator closer than :data:`CATCH_DISTANCE` to a prey.

    Args:
        d2: ``(B, M)`` squared pair distances.
        pairs: the pair layout of a copy.

    Returns:
        ``(B,)`` bool.
    """
    hit = d2[:, pairs.hunt] < CATCH_DISTANCE**2
    return np.asarray(hit[:, 0] if hit.shape[1] == 1 else hit.any(axis=1))


def inside_walls(pos: np.ndarray) -> np.ndarray:
    """Whether every robot body lies inside the walls, per copy: ``(B,)`` bool."""
    return np.asarray(((pos >= _LOW) & (pos <= _HIGH)).all(axis=(1, 2)))
