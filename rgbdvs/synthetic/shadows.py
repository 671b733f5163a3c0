"""Shadows of local lights: is the segment from a light to a surface point blocked by a box?

Testing every (point, box) pair would cost points × boxes slab tests per light. Seen from
above, a box can block the segment to a point only if the point's azimuth around the light
falls within the angle the box's footprint circle subtends, and the point lies beyond the
circle's near side; points sorted by azimuth give each box its candidate points as one
contiguous run (``np.searchsorted``), and only those pairs get the slab test.
"""

from __future__ import annotations

import numpy as np

from rgbdvs.synthetic.scene import BoxArray, rotate_z

# Surface points are moved this far along their normal before the test, so that a lit face
# does not shadow itself.
SURFACE_OFFSET_M = 0.01


def _azimuth_runs(lo: np.ndarray, hi: np.ndarray, azimuth_sorted: np.ndarray):
    """Start and stop (B', ) indices into the sorted azimuths of each interval [lo, hi],
    an interval reaching past ±pi split in two; returns (starts, stops, owner) with owner the
    interval each run belongs to."""
    pieces = [(np.maximum(lo, -np.pi), np.minimum(hi, np.pi), np.arange(len(lo)))]
    wrap_lo, wrap_hi = np.flatnonzero(lo < -np.pi), np.flatnonzero(hi > np.pi)
    pieces.append((lo[wrap_lo] + 2 * np.pi, np.full(len(wrap_lo), np.pi), wrap_lo))
    pieces.append((np.full(len(wrap_hi), -np.pi), hi[wrap_hi] - 2 * np.pi, wrap_hi))
    a, b, owner = (np.concatenate(p) for p in zip(*pieces))
    return (np.searchsorted(azimuth_sorted, a, "left"), np.searchsorted(azimuth_sorted, b, "right"), owner)


def _candidate_pairs(points: np.ndarray, light: np.ndarray, boxes: BoxArray):
    """(point index, box index) pairs (P,) each whose segment may cross the box, by footprint."""
    rel = points[:, :2] - light[:2]
    reach = np.hypot(rel[:, 0], rel[:, 1])  # (K,) horizontal distance light → point
    azimuth = np.arctan2(rel[:, 1], rel[:, 0])
    order = np.argsort(azimuth, kind="stable")
    rc = boxes.center[:, :2] - light[:2]
    dist = np.hypot(rc[:, 0], rc[:, 1])  # (B,) light → footprint centre
    radius = np.hypot(boxes.half[:, 0], boxes.half[:, 1])  # footprint circle
    box = np.flatnonzero(dist - radius < reach.max())
    inside = dist[box] <= radius[box]  # the light is above the footprint circle: every azimuth
    with np.errstate(divide="ignore", invalid="ignore"):
        half_angle = np.where(inside, np.pi, np.arcsin(np.clip(radius[box] / dist[box], 0.0, 1.0)))
    centre = np.where(inside, 0.0, np.arctan2(rc[box, 1], rc[box, 0]))
    start, stop, owner = _azimuth_runs(centre - half_angle, centre + half_angle, azimuth[order])
    count = stop - start
    run = np.repeat(np.arange(len(count)), count)
    k = np.arange(int(count.sum())) - np.repeat(np.cumsum(count) - count, count)
    point, box = order[start[run] + k], box[owner[run]]
    near = reach[point] >= dist[box] - radius[box]  # the point lies beyond the circle's near side
    z_lo, z_hi = np.minimum(points[point, 2], light[2]), np.maximum(points[point, 2], light[2])
    bottom, top = boxes.center[box, 2] - boxes.half[box, 2], boxes.center[box, 2] + boxes.half[box, 2]
    keep = near & (bottom < z_hi) & (top > z_lo)  # the box spans some of the segment's heights
    return point[keep], box[keep]


def segments_blocked(points: np.ndarray, light: np.ndarray, boxes: BoxArray) -> np.ndarray:
    """(K,) bool: whether the open segment from ``light`` (3,) to each of ``points`` (K, 3)
    passes through a box (slab test in each box's own frame)."""
    points, light = np.asarray(points, np.float64), np.asarray(light, np.float64)
    blocked = np.zeros(len(points), bool)
    if len(points) == 0 or len(boxes) == 0:
        return blocked
    point, box = _candidate_pairs(points, light, boxes)
    if len(point) == 0:
        return blocked
    yaw = -boxes.yaw[box]
    o = rotate_z(light[None] - boxes.center[box], yaw)
    d = rotate_z(points[point] - light[None], yaw)  # t = 1 at the point
    d = np.where(np.abs(d) < 1e-12, 1e-12, d)
    t1, t2 = (-boxes.half[box] - o) / d, (boxes.half[box] - o) / d
    tnear, tfar = np.minimum(t1, t2).max(1), np.maximum(t1, t2).min(1)
    hit = (tnear < tfar) & (tfar > 0.0) & (tnear < 1.0)
    blocked[point[hit]] = True
    return blocked
