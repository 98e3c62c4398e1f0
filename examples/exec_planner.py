#!/usr/bin/env python3
"""A lane-keeping IDM planner for bench, in plain Python (standard library only).

It speaks the bench planner protocol (docs/protocol.md) on stdin/stdout:

    bench run --planners "exec:python3 examples/exec_planner.py" --seeds 1 --out runs/py

Steering: pure pursuit along the lane the ego is on and its first successors. Speed: the
Intelligent Driver Model behind the nearest agent in the ego's corridor, stopping at the end of a
lane whose light is red or yellow. Options: --framing jsonl|msgpack (default jsonl); for bench's
own tests and benchmarks, --fault crash|hang|garbage|wrong-batch (at frame 5) and --constant
(answer zero actions without planning: the protocol's own cost).
"""
import json
import math
import struct
import sys

# --- a minimal MessagePack codec: maps, arrays, strings, ints, floats, bools, nil -------------


def mp_pack(v, out):
    if v is None:
        out.append(0xC0)
    elif v is True:
        out.append(0xC3)
    elif v is False:
        out.append(0xC2)
    elif isinstance(v, int):
        if 0 <= v < 128:
            out.append(v)
        elif -32 <= v < 0:
            out.append(v & 0xFF)
        else:
            out.append(0xD3)
            out += struct.pack(">q", v)
    elif isinstance(v, float):
        out.append(0xCB)
        out += struct.pack(">d", v)
    elif isinstance(v, str):
        b = v.encode()
        out.append(0xDB)
        out += struct.pack(">I", len(b)) + b
    elif isinstance(v, (list, tuple)):
        out.append(0xDD)
        out += struct.pack(">I", len(v))
        for x in v:
            mp_pack(x, out)
    elif isinstance(v, dict):
        out.append(0xDF)
        out += struct.pack(">I", len(v))
        for k, x in v.items():
            mp_pack(k, out)
            mp_pack(x, out)
    else:
        raise TypeError(type(v))


def mp_unpack(b, i=0):
    t = b[i]
    if t <= 0x7F:
        return t, i + 1
    if t >= 0xE0:
        return t - 256, i + 1
    if 0x80 <= t <= 0x8F:
        return mp_map(b, i + 1, t & 0x0F)
    if 0x90 <= t <= 0x9F:
        return mp_array(b, i + 1, t & 0x0F)
    if 0xA0 <= t <= 0xBF:
        n = t & 0x1F
        return b[i + 1:i + 1 + n].decode(), i + 1 + n
    fixed = {0xC0: None, 0xC2: False, 0xC3: True}
    if t in fixed:
        return fixed[t], i + 1
    ints = {0xCC: ">B", 0xCD: ">H", 0xCE: ">I", 0xCF: ">Q", 0xD0: ">b", 0xD1: ">h", 0xD2: ">i", 0xD3: ">q",
            0xCA: ">f", 0xCB: ">d"}
    if t in ints:
        n = struct.calcsize(ints[t])
        return struct.unpack(ints[t], b[i + 1:i + 1 + n])[0], i + 1 + n
    lens = {0xD9: ">B", 0xDA: ">H", 0xDB: ">I", 0xDC: ">H", 0xDD: ">I", 0xDE: ">H", 0xDF: ">I"}
    if t in lens:
        k = struct.calcsize(lens[t])
        n = struct.unpack(lens[t], b[i + 1:i + 1 + k])[0]
        j = i + 1 + k
        if t <= 0xDB:
            return b[j:j + n].decode(), j + n
        if t <= 0xDD:
            return mp_array(b, j, n)
        return mp_map(b, j, n)
    raise ValueError("unsupported MessagePack type 0x%02x" % t)


def mp_array(b, i, n):
    out = []
    for _ in range(n):
        v, i = mp_unpack(b, i)
        out.append(v)
    return out, i


def mp_map(b, i, n):
    out = {}
    for _ in range(n):
        k, i = mp_unpack(b, i)
        v, i = mp_unpack(b, i)
        out[k] = v
    return out, i


# --- framing ---------------------------------------------------------------------------------


class Channel:
    def __init__(self, framing):
        self.framing = framing
        self.inp = sys.stdin.buffer
        self.out = sys.stdout.buffer

    def read(self):
        if self.framing == "jsonl":
            line = self.inp.readline()
            return json.loads(line) if line else None
        head = self.inp.read(4)
        if len(head) < 4:
            return None
        (n,) = struct.unpack("<I", head)
        return mp_unpack(self.inp.read(n))[0]

    def write(self, msg):
        if self.framing == "jsonl":
            self.out.write(json.dumps(msg).encode() + b"\n")
        else:
            body = bytearray()
            mp_pack(msg, body)
            self.out.write(struct.pack("<I", len(body)) + bytes(body))
        self.out.flush()


# --- the planner -----------------------------------------------------------------------------

MAX_ACCEL, COMFORT_DECEL, HEADWAY_S, MIN_GAP_M, DEFAULT_SPEED = 1.5, 2.0, 1.5, 2.0, 12.0


def nearest_lane(lanes, x, y, yaw):
    best, best_d = None, 1e18
    for lane in lanes.values():
        pts = lane["centerline"]
        for a, b in zip(pts, pts[1:]):
            dx, dy = b[0] - a[0], b[1] - a[1]
            heading = math.atan2(dy, dx)
            if abs(math.atan2(math.sin(heading - yaw), math.cos(heading - yaw))) > 1.0:
                continue
            L2 = dx * dx + dy * dy or 1e-9
            t = max(0.0, min(1.0, ((x - a[0]) * dx + (y - a[1]) * dy) / L2))
            d = math.hypot(a[0] + t * dx - x, a[1] + t * dy - y)
            if d < best_d:
                best, best_d = lane, d
    return best


def path_ahead(lanes, lane, length=60.0):
    pts, total = list(lane["centerline"]), 0.0
    current = lane
    while total < length and current["successors"]:
        current = lanes[current["successors"][0]]
        pts += current["centerline"][1:]
        total += sum(math.dist(a, b) for a, b in zip(current["centerline"], current["centerline"][1:]))
    return pts


def to_ego(x, y, yaw, px, py):
    dx, dy = px - x, py - y
    c, s = math.cos(yaw), math.sin(yaw)
    return c * dx + s * dy, -s * dx + c * dy


def plan_one(scene, view):
    ego = view["ego"]
    x, y, yaw, v = ego["x"], ego["y"], ego["yaw"], max(ego["speed"], 0.0)
    lanes = scene["lanes"]
    lane = nearest_lane(lanes, x, y, yaw)
    if lane is None:
        return {"kind": "action", "accel_mps2": -COMFORT_DECEL if v > 0 else 0.0, "yaw_rate_radps": 0.0}
    # Pure pursuit on a look-ahead point of the lane path.
    look = max(6.0, 1.2 * v)
    target = None
    for px, py in path_ahead(lanes, lane):
        lx, ly = to_ego(x, y, yaw, px, py)
        if lx > 0 and math.hypot(lx, ly) >= look:
            target = (lx, ly)
            break
    yaw_rate = 0.0
    if target is not None:
        lx, ly = target
        curvature = 2.0 * ly / (lx * lx + ly * ly)
        yaw_rate = max(-0.7, min(0.7, curvature * max(v, 1.0)))
    # IDM behind the nearest agent in the corridor, or the end of a lane with a stop light.
    v0 = lane.get("speed_limit_mps") or DEFAULT_SPEED
    gap, lead_v = None, 0.0
    for a in view["agents"]:
        lx, ly = to_ego(x, y, yaw, a["x"], a["y"])
        if 0 < lx < 60 and abs(ly) < 1.8:
            g = lx - 0.5 * (scene["ego_length_m"] + a["length"])
            if gap is None or g < gap:
                gap, lead_v = g, math.hypot(a["vx"], a["vy"])
    red = {light["lane"] for light in view["lights"] if light["state"] in ("red", "yellow")}
    if lane["id"] in red:
        end = lane["centerline"][-1]
        lx, _ = to_ego(x, y, yaw, end[0], end[1])
        g = lx - 0.5 * scene["ego_length_m"]
        if g > -1.0 and (gap is None or g < gap):
            gap, lead_v = max(g, 0.1), 0.0
    accel = MAX_ACCEL * (1.0 - (v / v0) ** 4)
    if gap is not None:
        s_star = MIN_GAP_M + v * HEADWAY_S + v * (v - lead_v) / (2.0 * math.sqrt(MAX_ACCEL * COMFORT_DECEL))
        accel -= MAX_ACCEL * (max(s_star, 0.0) / max(gap, 0.1)) ** 2
    accel = max(-6.0, min(MAX_ACCEL, accel))
    return {"kind": "action", "accel_mps2": accel, "yaw_rate_radps": yaw_rate}


def main():
    args = sys.argv[1:]
    framing = args[args.index("--framing") + 1] if "--framing" in args else "jsonl"
    fault = args[args.index("--fault") + 1] if "--fault" in args else None
    constant = "--constant" in args
    hello = json.loads(sys.stdin.buffer.readline())
    if hello.get("protocol") != 1 or framing not in hello.get("framings", []):
        sys.stderr.write("unsupported protocol or framing: %r\n" % hello)
        return 2
    sys.stdout.buffer.write(json.dumps({"type": "hello", "protocol": 1, "name": "python-lane-idm",
                                        "framing": framing, "observation": "state"}).encode() + b"\n")
    sys.stdout.buffer.flush()
    ch = Channel(framing)
    scenes = {}
    while True:
        msg = ch.read()
        if msg is None or msg["type"] == "bye":
            return 0
        if msg["type"] == "reset":
            scenes = {}
            for s in msg["scenes"]:
                s["lanes"] = {lane["id"]: lane for lane in s["lanes"]}
                scenes[s["slot"]] = s
            ch.write({"type": "ready"})
        elif msg["type"] == "step":
            if fault and msg["frame"] == 5:
                if fault == "crash":
                    sys.stderr.write("fault test: crashing on purpose\n")
                    sys.exit(3)
                if fault == "hang":
                    import time
                    time.sleep(3600)
                if fault == "garbage":
                    sys.stdout.buffer.write(b"\x00this is not a message\n")
                    sys.stdout.buffer.flush()
                    continue
            if constant:
                plans = [{"kind": "action", "accel_mps2": 0.0, "yaw_rate_radps": 0.0} for _ in msg["views"]]
            else:
                plans = [plan_one(scenes[v["slot"]], v) for v in msg["views"]]
            if fault == "wrong-batch" and msg["frame"] == 5:
                plans = plans[:-1]
            ch.write({"type": "plans", "plans": plans})


if __name__ == "__main__":
    sys.exit(main())
