"""What the tests share: paths, a small map, and a fake bench that drives a planner process."""

import json
import os
import struct
import subprocess
import sys
import threading

import msgpack

import bench_planner

REPO = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
EXAMPLES = os.path.join(REPO, "examples", "python")
CRUISE = os.path.join(EXAMPLES, "cruise.py")
STOPPER = os.path.join(EXAMPLES, "stopper.py")


def lane(lane_id, centerline, successors=(), left=(), right=(), control="none", limit=None):
    return {"id": lane_id, "centerline": [list(p) for p in centerline], "successors": list(successors),
            "left_neighbours": list(left), "right_neighbours": list(right), "traffic_control": control,
            "in_junction": False, "speed_limit_mps": limit}


def scene(slot=0, route=(1, 2)):
    """A straight road along +x: lanes 1 then 2 at y = 0 (the route), lane 3 beside 1 at y = 3.5."""
    return {"slot": slot, "id": "straight-%d" % slot, "dt_s": 0.1, "ego_length_m": 4.5, "ego_width_m": 1.9,
            "lanes": [lane(1, [(0, 0), (50, 0), (100, 0)], successors=[2], left=[3], control="signal", limit=13.9),
                      lane(2, [(100, 0), (200, 0)], limit=13.9),
                      lane(3, [(0, 3.5), (100, 3.5)], right=[1], limit=13.9)],
            "crosswalks": [[[120, -5], [124, -5], [124, 5], [120, 5]]],
            "route": list(route), "goal": {"x": 190.0, "y": 0.0, "yaw": 0.0, "speed": 10.0} if route else None}


def view(slot, frame, x, y, yaw, speed, agents=(), lights=()):
    return {"slot": slot, "frame": frame, "ego": {"x": x, "y": y, "yaw": yaw, "speed": speed},
            "agents": list(agents), "lights": list(lights)}


def agent(agent_id, x, y, vx=0.0, kind="car"):
    return {"id": agent_id, "kind": kind, "x": x, "y": y, "yaw": 0.0, "length": 4.5, "width": 1.9, "vx": vx, "vy": 0.0}


BENCH_HELLO = {"type": "hello", "protocol": 1, "framings": ["msgpack", "jsonl"], "observations": ["state"]}


class FakeBench:
    """bench's side of the protocol, written here from docs/protocol.md (not with the package's
    codec): starts ``python -m bench_planner ARGS`` and talks to it over pipes."""

    def __init__(self, *args, timeout_s=60):
        env = dict(os.environ)
        # The planner process imports the same bench_planner as these tests.
        here = os.path.dirname(os.path.dirname(os.path.abspath(bench_planner.__file__)))
        env["PYTHONPATH"] = os.pathsep.join([here] + ([env["PYTHONPATH"]] if env.get("PYTHONPATH") else []))
        self.proc = subprocess.Popen([sys.executable, "-m", "bench_planner"] + list(args), cwd=REPO, env=env,
                                     stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
        self.watchdog = threading.Timer(timeout_s, self.proc.kill)
        self.watchdog.start()
        self.framing = None

    def hello(self, hello=None):
        self.proc.stdin.write(json.dumps(hello or BENCH_HELLO).encode() + b"\n")
        self.proc.stdin.flush()
        reply = json.loads(self.proc.stdout.readline())
        self.framing = reply.get("framing")
        return reply

    def send(self, msg):
        if self.framing == "msgpack":
            body = msgpack.packb(msg, use_bin_type=True)
            self.proc.stdin.write(struct.pack("<I", len(body)) + body)
        else:
            self.proc.stdin.write(json.dumps(msg).encode() + b"\n")
        self.proc.stdin.flush()

    def receive(self):
        if self.framing == "msgpack":
            head = self.proc.stdout.read(4)
            if len(head) < 4:
                return None
            return msgpack.unpackb(self.proc.stdout.read(struct.unpack("<I", head)[0]), raw=False)
        line = self.proc.stdout.readline()
        return json.loads(line) if line else None

    def ask(self, msg):
        self.send(msg)
        return self.receive()

    def finish(self):
        """Sends bye, closes stdin; the exit status and stderr."""
        try:
            self.send({"type": "bye"})
        except BrokenPipeError:
            pass
        return self.wait()

    def wait(self):
        _, err = self.proc.communicate()
        self.watchdog.cancel()
        return self.proc.returncode, err.decode(errors="replace")

    def kill(self):
        self.proc.kill()
        return self.wait()
