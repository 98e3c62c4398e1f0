"""Stopper: a lane-keeping IDM that stops behind the agent ahead and at red and yellow lights.

    pip install ./python
    bench run --planners "exec:bench-planner examples/python/stopper.py" --seeds 1 --out runs/stopper

The planner that was examples/exec_planner.py (its handshake name is still python-lane-idm), on
the bench_planner package. Steering: pure pursuit along the nearest lane aligned with the heading
and its first successors (it does not read the route). Speed: the Intelligent Driver Model behind
the nearest agent in the ego's corridor, or behind the end of its lane where that lane's light is
red or yellow.

Options, for bench's own tests and benchmarks (`bench-planner examples/python/stopper.py
--constant`): --constant answers zero actions without planning (the protocol's own cost);
--fault crash|hang|garbage|wrong-batch misbehaves at frame 5.
"""

import argparse
import math
import os
import sys
import time

from bench_planner import Planner, action, encode_message
from bench_planner.geometry import lanes_by_id, nearest_lane, path_ahead, pure_pursuit, to_ego

MAX_ACCEL, COMFORT_DECEL, HEADWAY_S, MIN_GAP_M, DEFAULT_SPEED = 1.5, 2.0, 1.5, 2.0, 12.0  # SI units
MAX_BRAKE = 6.0  # m/s²
CORRIDOR_M, CORRIDOR_HALF_WIDTH_M = 60.0, 1.8  # agents ahead within this box are leaders
FAULTS, FAULT_FRAME = ("crash", "hang", "garbage", "wrong-batch"), 5


class Stopper(Planner):
    name = "python-lane-idm"

    def __init__(self, constant=False, fault=None):
        super().__init__()
        self.constant, self.fault = constant, fault

    @classmethod
    def from_args(cls, args):
        parser = argparse.ArgumentParser(prog="bench-planner stopper.py", description="A lane-keeping IDM.")
        parser.add_argument("--constant", action="store_true", help="answer zero actions without planning")
        parser.add_argument("--fault", choices=FAULTS, help="misbehave so at frame %d" % FAULT_FRAME)
        opts = parser.parse_args(args)
        return cls(constant=opts.constant, fault=opts.fault)

    def reset(self, seed, scenes):
        super().reset(seed, scenes)
        self.lanes = {slot: lanes_by_id(scene) for slot, scene in self.scenes.items()}

    def plan(self, views):
        if self.constant:
            plans = [action(0.0, 0.0) for _ in views]
        else:
            plans = [self.plan_one(self.scenes[v["slot"]], self.lanes[v["slot"]], v) for v in views]
        if self.fault and any(v["frame"] == FAULT_FRAME for v in views):
            self.misbehave(plans)
        return plans

    def misbehave(self, plans):
        """The fault asked for; every one but a crash then waits for bench to end the process."""
        if self.fault == "crash":
            sys.stderr.write("fault test: crashing on purpose\n")
            sys.exit(3)
        if self.fault == "garbage":
            os.write(1, b"\x00this is not a message\n")  # fd 1 is the protocol's pipe
        elif self.fault == "wrong-batch":
            os.write(1, encode_message({"type": "plans", "plans": plans[:-1]}, self.framing))
        time.sleep(3600)

    def plan_one(self, scene, lanes, view):
        ego = view["ego"]
        x, y, yaw, v = ego["x"], ego["y"], ego["yaw"], max(ego["speed"], 0.0)
        lane, _ = nearest_lane(lanes, x, y, yaw)
        if lane is None:
            return action(-COMFORT_DECEL if v > 0 else 0.0, 0.0)
        yaw_rate = pure_pursuit(path_ahead(lanes, lane), x, y, yaw, v)
        # IDM behind the nearest agent in the corridor, or the end of a lane with a stop light.
        v0 = lane.get("speed_limit_mps") or DEFAULT_SPEED
        gap, lead_v = None, 0.0
        for a in view["agents"]:
            lx, ly = to_ego(x, y, yaw, a["x"], a["y"])
            if 0 < lx < CORRIDOR_M and abs(ly) < CORRIDOR_HALF_WIDTH_M:
                g = lx - 0.5 * (scene["ego_length_m"] + a["length"])
                if gap is None or g < gap:
                    gap, lead_v = g, math.hypot(a["vx"], a["vy"])
        stop = {light["lane"] for light in view["lights"] if light["state"] in ("red", "yellow")}
        if lane["id"] in stop:
            end = lane["centerline"][-1]
            lx, _ = to_ego(x, y, yaw, end[0], end[1])
            g = lx - 0.5 * scene["ego_length_m"]
            if g > -1.0 and (gap is None or g < gap):
                gap, lead_v = max(g, 0.1), 0.0
        accel = MAX_ACCEL * (1.0 - (v / v0) ** 4)
        if gap is not None:
            s_star = MIN_GAP_M + v * HEADWAY_S + v * (v - lead_v) / (2.0 * math.sqrt(MAX_ACCEL * COMFORT_DECEL))
            accel -= MAX_ACCEL * (max(s_star, 0.0) / max(gap, 0.1)) ** 2
        return action(max(-MAX_BRAKE, min(MAX_ACCEL, accel)), yaw_rate)
