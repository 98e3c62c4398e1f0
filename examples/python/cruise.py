"""Cruise: holds a constant speed and steers along the route's lane centerlines.

    pip install ./python
    bench run --planners "exec:bench-planner examples/python/cruise.py" --seeds 1 --out runs/cruise

Speed: the ego's speed at the first frame of each scene (10 m/s where it starts standing), held
by a proportional controller. Steering: pure pursuit along the nearest lane of the route (aligned
with the heading, within 4 m) and its successors, preferring the route's at each lane end; off
the route along the nearest aligned lane within 10 m; straight on along the heading where there
is none. It ignores agents and lights: a baseline to beat, not a driver.
"""

from bench_planner import Planner, action
from bench_planner.geometry import lanes_by_id, nearest_lane, path_ahead, pure_pursuit

STANDING_MPS = 0.5  # slower than this at the first frame: the ego starts standing
DEFAULT_SPEED_MPS = 10.0  # the cruise speed of an ego that starts standing
SPEED_GAIN_PER_S = 0.5  # acceleration per m/s of speed error, 1/s
MAX_ACCEL_MPS2, MAX_DECEL_MPS2 = 1.5, 3.0
ROUTE_SNAP_M, LANE_SNAP_M = 4.0, 10.0  # how far a lane may be to be followed


class Cruise(Planner):
    name = "python-cruise"

    def reset(self, seed, scenes):
        super().reset(seed, scenes)
        self.lanes = {slot: lanes_by_id(scene) for slot, scene in self.scenes.items()}
        self.cruise_mps = {}  # by slot, set at a scene's first frame

    def plan(self, views):
        return [self.plan_one(view) for view in views]

    def plan_one(self, view):
        slot, ego = view["slot"], view["ego"]
        x, y, yaw, v = ego["x"], ego["y"], ego["yaw"], max(ego["speed"], 0.0)
        target = self.cruise_mps.setdefault(slot, v if v > STANDING_MPS else DEFAULT_SPEED_MPS)
        accel = max(-MAX_DECEL_MPS2, min(MAX_ACCEL_MPS2, SPEED_GAIN_PER_S * (target - v)))
        return action(accel, self.steer(slot, x, y, yaw, v))

    def steer(self, slot, x, y, yaw, v):
        """The yaw rate (rad/s) towards the route's centerline, or 0 along the heading."""
        lanes, route = self.lanes[slot], self.scenes[slot]["route"] or []
        lane, d = nearest_lane(lanes, x, y, yaw, ids=route)
        if lane is None or d > ROUTE_SNAP_M:
            lane, d = nearest_lane(lanes, x, y, yaw)
        if lane is None or d > LANE_SNAP_M:
            return 0.0
        return pure_pursuit(path_ahead(lanes, lane, prefer=set(route)), x, y, yaw, v)
