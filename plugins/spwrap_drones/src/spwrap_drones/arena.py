"""The closed box arena of the drones env: bounds, floor, start positions, camera.

The box ``box_size = (X, Y, Z)`` spans ``x`` in ``[-X/2, X/2]``, ``y`` in ``[-Y/2, Y/2]`` and
``z`` in ``[0, Z]``. Only the floor is a body (a collision plane); the walls and the ceiling
are bounds checks of the env's rules. When the env renders, the floor gets a visual slab and
the box's top and vertical edges are drawn as thin visual-only bars.

Example:
    >>> arena = Arena((3.0, 3.0, 2.0))
    >>> arena.fixed_starts(1, 1)
    [(-1.0, 0.0, 1.0), (1.0, 0.0, 1.0)]
    >>> arena.inside((1.4, -1.4, 1.9)), arena.inside((1.6, 0.0, 1.0))
    (True, False)
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import pybullet as p

from spwrap.errors import ConfigError

Point = tuple[float, float, float]

FLOOR_COLOR = (0.55, 0.6, 0.55, 1.0)
EDGE_COLOR = (0.3, 0.3, 0.3, 1.0)


class Arena:
    """Geometry of the box and the bodies that stand for it.

    Args:
        box_size: ``(X, Y, Z)`` in m.
    """

    def __init__(self, box_size: Sequence[float]) -> None:
        self.size: Point = (float(box_size[0]), float(box_size[1]), float(box_size[2]))
        self.half: Point = (self.size[0] / 2, self.size[1] / 2, self.size[2] / 2)
        self.diagonal = math.sqrt(sum(s * s for s in self.size))

    def inside(self, xyz: Sequence[float]) -> bool:
        """Whether a point is within the walls and under the ceiling (the floor is the env's
        own rule, with its threshold)."""
        hx, hy, _ = self.half
        return abs(xyz[0]) <= hx and abs(xyz[1]) <= hy and xyz[2] <= self.size[2]

    def fixed_starts(self, n_predators: int, n_prey: int) -> list[Point]:
        """Predators on the line ``x = -X/3``, prey on ``x = +X/3``, spread along y (0.5 m
        apart, less when the box is narrow), all at mid-height: ``(-1, 0, 1)`` and
        ``(1, 0, 1)`` for 1 vs 1 in the default box."""
        hx, hy, hz = self.half
        starts: list[Point] = []
        for sign, count in ((-1.0, n_predators), (1.0, n_prey)):
            gap = min(0.5, 1.6 * hy / max(1, count))
            starts += [
                (sign * 2.0 * hx / 3.0, (i - (count - 1) / 2.0) * gap, hz) for i in range(count)
            ]
        return starts

    def random_starts(self, rng: np.random.Generator, n: int, min_separation: float) -> list[Point]:
        """``n`` uniform starts at least 0.3 m (less in a small box) from the walls, floor
        and ceiling, pairwise ``min_separation`` apart (rejection sampling from ``rng``).

        Raises:
            ConfigError: no such placement was found in 1000 draws.
        """
        hx, hy, hz = self.half
        margin = min(0.3, 0.25 * min(self.size))
        low = np.array([-hx + margin, -hy + margin, margin])
        high = np.array([hx - margin, hy - margin, 2 * hz - margin])
        for _ in range(1000):
            pts = rng.uniform(low, high, size=(n, 3))
            gaps = np.linalg.norm(pts[:, None] - pts[None], axis=-1)
            gaps[np.diag_indices(n)] = np.inf
            if gaps.min() >= min_separation:
                return [(float(x), float(y), float(z)) for x, y, z in pts]
        raise ConfigError(
            f"min_separation={min_separation} m: could not place {n} drones that far apart "
            f"in a box of {self.size} m; lower min_separation or enlarge box_size"
        )

    def build(self, client: int, visual: bool) -> int:
        """Create the floor plane in ``client`` (with the visual slab and edges if
        ``visual``) and return the floor's body id."""
        plane = p.createCollisionShape(p.GEOM_PLANE, physicsClientId=client)
        floor = p.createMultiBody(0.0, plane, physicsClientId=client)
        if not visual:
            return floor
        hx, hy, hz = self.half
        slab = p.createVisualShape(
            p.GEOM_BOX, halfExtents=(hx, hy, 0.001), rgbaColor=FLOOR_COLOR, physicsClientId=client
        )
        p.createMultiBody(0.0, -1, slab, basePosition=(0, 0, 0.0005), physicsClientId=client)
        t = 0.006
        edges = []
        for sx in (-1, 1):
            for sy in (-1, 1):
                edges.append(((t, t, hz), (sx * hx, sy * hy, hz)))
            edges.append(((t, hy, t), (sx * hx, 0.0, 2 * hz)))
        for sy in (-1, 1):
            edges.append(((hx, t, t), (0.0, sy * hy, 2 * hz)))
        for half, centre in edges:
            bar = p.createVisualShape(
                p.GEOM_BOX, halfExtents=half, rgbaColor=EDGE_COLOR, physicsClientId=client
            )
            p.createMultiBody(0.0, -1, bar, basePosition=centre, physicsClientId=client)
        return floor

    def camera(
        self, client: int, width: int, height: int
    ) -> tuple[Sequence[float], Sequence[float]]:
        """View and projection matrices of a camera that sees the whole box from above a
        front corner."""
        hx, hy, hz = self.half
        view = p.computeViewMatrix(
            cameraEyePosition=(-0.6 * hx, -2.6 * hy, 3.2 * hz),
            cameraTargetPosition=(0.0, 0.0, 0.7 * hz),
            cameraUpVector=(0.0, 0.0, 1.0),
            physicsClientId=client,
        )
        proj = p.computeProjectionMatrixFOV(
            fov=55.0, aspect=width / height, nearVal=0.05, farVal=30.0, physicsClientId=client
        )
        return view, proj
