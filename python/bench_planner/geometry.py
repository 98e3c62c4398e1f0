"""Small geometry helpers over the protocol's dicts: frames, lanes, pure pursuit.

Angles are radians, distances metres; the ego frame has x forward and y to the left.
"""

import math


def wrap_angle(angle):
    """``angle`` wrapped into [-π, π]."""
    return math.atan2(math.sin(angle), math.cos(angle))


def to_ego(x, y, yaw, px, py):
    """The world point ``(px, py)`` in the frame of a pose ``(x, y, yaw)``."""
    dx, dy = px - x, py - y
    c, s = math.cos(yaw), math.sin(yaw)
    return c * dx + s * dy, -s * dx + c * dy


def lanes_by_id(scene):
    """The lanes of a ``reset`` scene as a dict by lane id."""
    return {lane["id"]: lane for lane in scene["lanes"]}


def polyline_length(points):
    """The length of a polyline ``[[x, y], …]``."""
    return sum(math.dist(a, b) for a, b in zip(points, points[1:]))


def nearest_lane(lanes, x, y, yaw, ids=None, max_heading_error=1.0):
    """The lane whose centerline passes closest to ``(x, y)`` along a segment heading within
    ``max_heading_error`` of ``yaw``, and that distance: ``(lane, metres)``, or ``(None,
    inf)``. ``lanes`` is a dict by id; ``ids`` restricts the search to those lanes."""
    best, best_d = None, math.inf
    candidates = lanes.values() if ids is None else (lanes[i] for i in ids if i in lanes)
    for lane in candidates:
        pts = lane["centerline"]
        for a, b in zip(pts, pts[1:]):
            dx, dy = b[0] - a[0], b[1] - a[1]
            if abs(wrap_angle(math.atan2(dy, dx) - yaw)) > max_heading_error:
                continue
            length2 = dx * dx + dy * dy or 1e-9
            t = max(0.0, min(1.0, ((x - a[0]) * dx + (y - a[1]) * dy) / length2))
            d = math.hypot(a[0] + t * dx - x, a[1] + t * dy - y)
            if d < best_d:
                best, best_d = lane, d
    return best, best_d


_MAX_HOPS = 1000  # a ring of lanes of no length would otherwise never add up


def path_ahead(lanes, lane, length_m=60.0, prefer=()):
    """The centerline of ``lane`` followed by those of its successors until the successors add
    ``length_m``: at each lane end the first successor in ``prefer`` (e.g. the route's lane
    ids), else the first successor."""
    pts, total, current = list(lane["centerline"]), 0.0, lane
    for _ in range(_MAX_HOPS):
        nexts = [i for i in current["successors"] if i in lanes]
        if total >= length_m or not nexts:
            break
        current = lanes[next((i for i in nexts if i in prefer), nexts[0])]
        pts += current["centerline"][1:]
        total += polyline_length(current["centerline"])
    return pts


def pure_pursuit(path, x, y, yaw, speed, min_lookahead_m=6.0, lookahead_s=1.2, max_yaw_rate=0.7):
    """The yaw rate (rad/s) that steers the pose ``(x, y, yaw)`` at ``speed`` onto ``path``
    (``[[x, y], …]`` in the world frame): along the arc through the first point ahead at least
    ``max(min_lookahead_m, lookahead_s × speed)`` away, clipped to ``±max_yaw_rate``; 0 where
    no point is that far ahead."""
    look = max(min_lookahead_m, lookahead_s * speed)
    for px, py in path:
        lx, ly = to_ego(x, y, yaw, px, py)
        if lx > 0 and math.hypot(lx, ly) >= look:
            curvature = 2.0 * ly / (lx * lx + ly * ly)
            return max(-max_yaw_rate, min(max_yaw_rate, curvature * max(speed, 1.0)))
    return 0.0
