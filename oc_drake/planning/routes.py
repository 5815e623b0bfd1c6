"""Walking routes around the static props (tables, shelves, baskets, walls) and the other objects (pure numpy).

A straight walk from the robot to its stance may cross a table (seen in the eval: a box knocked
off its table lay on the far side, the walk to it ran into the table, and the robot stood there
pushing for 800 s). `route` returns the waypoints of the shortest path around the props'
footprints, from a visibility graph:

- each prop's footprint (its oriented bounding rectangle in x, y) inflated by
  `ROUTE_BLOCK_MARGIN_M` blocks a straight segment that crosses it;
- the nodes are the start, the goal and the corners of every footprint inflated by
  `ROUTE_CORNER_MARGIN_M` (more than the block margin, so that the path along a side is free);
- Dijkstra over the free segments gives the path; its inner nodes are the waypoints.

The movable objects other than the one a plan moves are obstacles too, at their measured poses
(`object_footprint`): in stack-boxes the walk from the first box, just put down at the stack, to the
second one went straight through it, pushed it 0.45 m along and fell over it (eval seed 0 #2).

A prop whose blocking footprint already holds the start or the goal blocks only with its bare
footprint: the robot stands at it on purpose (a grasp from a table puts the pelvis
`SUPPORT_CLEARANCE` outside the footprint, a place into a basket beside it) or has been pushed
against it, and may walk off along it but not through it. A prop whose bare footprint holds the
start or the goal (a point under a shelf's board) is no obstacle. When no path exists (a robot walled in), the straight
walk is returned as it is (no waypoints), as before routing: the keyframe IK or the monitor then
says what fails.
"""

from __future__ import annotations

import heapq
from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from oc_drake.models.scene import ObjectSpec, SceneSpec
from oc_drake.spatial import quat_to_rotation

FloatArray = NDArray[np.float64]

ROUTE_BLOCK_MARGIN_M = 0.12
"""A walk's pelvis path may not pass closer than this to a prop's footprint, m (the legs' half width)."""
ROUTE_CORNER_MARGIN_M = 0.40
"""The waypoints around a prop lie this far out from its footprint's corners, along both sides, m."""


class Footprint:
    """A prop's footprint: an oriented rectangle in the floor plane.

    Args:
        centre: (2,) m.
        yaw: rad.
        half: (2,) half extents along the prop's own x and y, m.
    """

    def __init__(self, centre: FloatArray, yaw: float, half: FloatArray) -> None:
        self.centre = np.asarray(centre, dtype=float)
        c, s = np.cos(yaw), np.sin(yaw)
        self.R = np.array([[c, -s], [s, c]])
        self.half = np.asarray(half, dtype=float)

    @staticmethod
    def of(prop: ObjectSpec) -> Footprint:
        """The footprint of ``prop`` (its pose's heading; props stand upright)."""
        R = np.asarray(prop.pose.rotation)
        return Footprint(
            np.asarray(prop.pose.position[:2]), float(np.arctan2(R[1, 0], R[0, 0])), np.asarray(prop.half_extents[:2])
        )

    def contains(self, point: FloatArray, margin: float) -> bool:
        """Whether ``point`` ((2,), m) lies inside the footprint inflated by ``margin`` (m)."""
        local = self.R.T @ (np.asarray(point, dtype=float) - self.centre)
        return bool(np.all(np.abs(local) < self.half + margin))

    def blocks(self, a: FloatArray, b: FloatArray, margin: float) -> bool:
        """Whether the segment from ``a`` to ``b`` ((2,) each, m) crosses the footprint inflated by ``margin``."""
        lo, hi = -(self.half + margin), self.half + margin
        pa = self.R.T @ (np.asarray(a, dtype=float) - self.centre)
        d = self.R.T @ (np.asarray(b, dtype=float) - np.asarray(a, dtype=float))
        t0, t1 = 0.0, 1.0
        for i in range(2):  # Liang-Barsky clipping against the slab of axis i
            if abs(d[i]) < 1e-12:
                if pa[i] <= lo[i] or pa[i] >= hi[i]:
                    return False
                continue
            ta, tb = (lo[i] - pa[i]) / d[i], (hi[i] - pa[i]) / d[i]
            t0, t1 = max(t0, min(ta, tb)), min(t1, max(ta, tb))
            if t0 >= t1:
                return False
        return True

    def corners(self, margin: float) -> FloatArray:
        """(4, 2) the corners of the footprint inflated by ``margin``, m."""
        h = self.half + margin
        signs = np.array([[1, 1], [-1, 1], [-1, -1], [1, -1]], dtype=float)
        return self.centre + (signs * h) @ self.R.T


def object_footprint(pose: FloatArray, half_extents: FloatArray) -> Footprint:
    """The footprint of a movable object at ``pose`` ((7,): position, quaternion w x y z), whatever its tilt.

    The rectangle about the object's heading (its x axis in the floor plane, or its y axis for a box
    on its end) that holds the box's vertices, so that a box lying on its side covers its side.
    """
    R = quat_to_rotation(np.asarray(pose[3:], dtype=float))
    axis = R[:2, 0] if float(np.hypot(R[0, 0], R[1, 0])) > 1e-6 else R[:2, 1]
    yaw = float(np.arctan2(axis[1], axis[0]))
    c, s = np.cos(yaw), np.sin(yaw)
    # The box's extent along the heading and across it: |R_yaw^T R| times the half extents.
    in_yaw = np.array([[c, s, 0.0], [-s, c, 0.0]]) @ R
    half = np.abs(in_yaw) @ np.asarray(half_extents, dtype=float)
    return Footprint(np.asarray(pose[:2], dtype=float), yaw, half)


def prop_footprints(scene: SceneSpec) -> list[Footprint]:
    """The footprints of the scene's static props."""
    return [Footprint.of(p) for p in scene.objects if not p.movable]


def route(start: FloatArray, goal: FloatArray, footprints: Sequence[Footprint]) -> list[FloatArray]:
    """The waypoints ((2,) each, m) of the shortest walk from ``start`` to ``goal`` around ``footprints``; ``[]`` for a straight walk.

    See the module docstring for the graph, and for props at the start or goal, and no path.
    """
    a, b = np.asarray(start, dtype=float), np.asarray(goal, dtype=float)
    obstacles = [
        (f, 0.0 if f.contains(a, ROUTE_BLOCK_MARGIN_M) or f.contains(b, ROUTE_BLOCK_MARGIN_M) else ROUTE_BLOCK_MARGIN_M)
        for f in footprints
        if not f.contains(a, 0.0) and not f.contains(b, 0.0)
    ]

    def free(p: FloatArray, q: FloatArray) -> bool:
        return not any(f.blocks(p, q, margin) for f, margin in obstacles)

    if free(a, b):
        return []
    nodes = [a, b]
    for f, _ in obstacles:
        for c in f.corners(ROUTE_CORNER_MARGIN_M):
            if not any(g.contains(c, margin) for g, margin in obstacles):
                nodes.append(c)
    n = len(nodes)
    best = np.full(n, np.inf)
    previous = np.full(n, -1)
    best[0] = 0.0
    queue = [(0.0, 0)]
    done = np.zeros(n, dtype=bool)
    while queue:
        cost, i = heapq.heappop(queue)
        if done[i]:
            continue
        done[i] = True
        if i == 1:
            break
        for j in range(n):
            if done[j] or j == i:
                continue
            step = float(np.linalg.norm(nodes[j] - nodes[i]))
            if cost + step < best[j] and free(nodes[i], nodes[j]):
                best[j] = cost + step
                previous[j] = i
                heapq.heappush(queue, (best[j], j))
    if not np.isfinite(best[1]):
        return []
    path = []
    k = int(previous[1])
    while k > 0:
        path.append(nodes[k])
        k = int(previous[k])
    return path[::-1]


__all__: Sequence[str] = (
    "Footprint",
    "ROUTE_BLOCK_MARGIN_M",
    "ROUTE_CORNER_MARGIN_M",
    "object_footprint",
    "prop_footprints",
    "route",
)
