"""Board geometry of the PyBullet maze plant: hole rims as rings of box primitives (thesis §1.2.1).

The plant's board surface is one static ``GEOM_PLANE`` (a single exact contact, no seams); the
ball's collision with it is switched off while the ball centre is over a hole, so the ball falls.
What it then meets is built here: around every hole a ring of yawed boxes whose inner faces are
the edges of a regular polygon inscribed in the hole circle. Those faces are the hole wall, their
top inner edges the rim. All primitives, no triangle mesh (``docs/pybullet_plant.md`` has the
measurements: triangle meshes and tiled boxes both made a rolling ball drift or tip near seams).

Coordinates: board frame [m], origin at the lower-left inner corner, x right, y up.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from stack.maze.layout import Maze

__all__ = ["RingBox", "hole_ring_boxes", "rect_disc_distance"]

_OVERLAP_M = 1e-6  # [m] extra tangential reach, so floating point leaves no cracks between boxes


@dataclass(frozen=True)
class RingBox:
    """One box of a hole rim, a prism from the board bottom to (just below) the board top.

    Attributes:
        hole_index: index into ``maze.holes``.
        center_m: box centre ``(x, y)`` in the board frame [m].
        half_extents_m: ``(radial, tangential)`` half sizes [m] (box x axis points away from
            the hole centre).
        yaw_rad: rotation of the box x axis from the board x axis [rad].
    """

    hole_index: int
    center_m: tuple[float, float]
    half_extents_m: tuple[float, float]
    yaw_rad: float

    def corners_m(self) -> np.ndarray:
        """The four corners ``(4, 2)`` of the box footprint [m]."""
        c, s = math.cos(self.yaw_rad), math.sin(self.yaw_rad)
        a, b = self.half_extents_m
        local = np.array([[a, b], [a, -b], [-a, -b], [-a, b]])
        return np.asarray(self.center_m) + local @ np.array([[c, s], [-s, c]])


def rect_disc_distance(box: RingBox, point_m: np.ndarray) -> float:
    """Distance [m] from ``point_m`` to the footprint of ``box`` (0 inside)."""
    c, s = math.cos(box.yaw_rad), math.sin(box.yaw_rad)
    d = np.asarray(point_m, dtype=np.float64) - np.asarray(box.center_m)
    local = np.array([c * d[0] + s * d[1], -s * d[0] + c * d[1]])
    excess = np.maximum(np.abs(local) - np.asarray(box.half_extents_m), 0.0)
    return float(np.hypot(*excess))


def hole_ring_boxes(maze: Maze, *, segments: int = 48, rim_width_m: float = 0.002) -> list[RingBox]:
    """The rim boxes of every hole of ``maze``.

    For hole ``h`` (centre ``c``, radius ``R``) and ``k = 0..segments-1``: the polygon edge ``k``
    has outward normal at angle ``phi_k = 2 pi (k + 1/2) / segments`` and lies at ``d = R
    cos(pi / segments)`` from ``c`` (the polygon's vertices are on the hole circle). Box ``k``
    spans ``[d, d + rim_width_m]`` along the normal and ``+-(d + rim_width_m) tan(pi/segments)``
    along the edge: it never enters the polygon, and the boxes together cover the whole ring
    between the polygon and radius ``d + rim_width_m`` (neighbours overlap outwards).

    Boxes that would reach into another hole's disc (overlapping or touching holes) are left out,
    as are boxes wholly outside the board (under the edge walls).
    """
    if segments < 8:
        raise ValueError("segments must be >= 8")
    if not rim_width_m > 0.0:
        raise ValueError("rim_width_m must be positive")
    holes = maze.holes_array
    W, H = float(maze.width_m), float(maze.height_m)
    half_angle = math.pi / segments
    boxes: list[RingBox] = []
    for h in range(holes.shape[0]):
        cx, cy, radius = (float(v) for v in holes[h])
        d = radius * math.cos(half_angle)
        outer = d + rim_width_m
        half_radial = 0.5 * rim_width_m
        half_tangential = outer * math.tan(half_angle) + _OVERLAP_M
        reach = math.hypot(outer, half_tangential)  # farthest a box corner gets from the centre
        centre_gap = np.hypot(holes[:, 0] - cx, holes[:, 1] - cy) - holes[:, 2]
        neighbours = [j for j in range(holes.shape[0]) if j != h and centre_gap[j] < reach]
        for k in range(segments):
            phi = 2.0 * math.pi * (k + 0.5) / segments
            mid = d + half_radial
            box = RingBox(
                hole_index=h,
                center_m=(cx + mid * math.cos(phi), cy + mid * math.sin(phi)),
                half_extents_m=(half_radial, half_tangential),
                yaw_rad=phi,
            )
            corners = box.corners_m()
            if (
                corners[:, 0].max() < 0.0
                or corners[:, 0].min() > W
                or corners[:, 1].max() < 0.0
                or corners[:, 1].min() > H
            ):
                continue  # under an edge wall, unreachable
            if any(rect_disc_distance(box, holes[j, 0:2]) < holes[j, 2] for j in neighbours):
                continue  # would cover part of another hole
            boxes.append(box)
    return boxes
