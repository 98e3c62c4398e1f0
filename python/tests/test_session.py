"""Whole sessions: serve() over in-memory streams, and the example planners as processes
driven by a fake bench (hello, reset with one scene, two steps, bye)."""

import io
import json
import os
import tempfile
import textwrap
import unittest

from bench_planner import Planner, action, encode_message, read_message, serve
from bench_planner.cli import load_planner_class

from support import BENCH_HELLO, CRUISE, STOPPER, FakeBench, agent, scene, view


def session_bytes(messages, framing, hello=BENCH_HELLO):
    return json.dumps(hello).encode() + b"\n" + b"".join(encode_message(m, framing) for m in messages)


def run_serve(planner, messages, framing="msgpack", forced=None, hello=BENCH_HELLO):
    """serve() over a session written in advance: (status, answers after the hello, stderr)."""
    out, err = io.BytesIO(), io.StringIO()
    status = serve(planner, io.BytesIO(session_bytes(messages, framing, hello)), out, framing=forced, stderr=err)
    out.seek(0)
    hello_line = json.loads(out.readline())
    answers = []
    while True:
        msg = read_message(out, hello_line["framing"])
        if msg is None:
            return status, answers, err.getvalue()
        answers.append(msg)


def example(path):
    return load_planner_class(path).from_args([])


RESET = {"type": "reset", "seed": 3, "scenes": [scene(0)]}
STEPS = [{"type": "step", "frame": 0, "views": [view(0, 0, 10.0, 0.5, 0.0, 8.0)]},
         {"type": "step", "frame": 1, "views": [view(0, 1, 10.8, 0.45, -0.01, 8.0)]}]


class ServeTest(unittest.TestCase):
    def test_a_whole_session_in_both_framings(self):
        for framing in ("msgpack", "jsonl"):
            hello = BENCH_HELLO if framing == "msgpack" else dict(BENCH_HELLO, framings=["jsonl"])
            status, answers, err = run_serve(example(CRUISE), [RESET] + STEPS + [{"type": "bye"}], framing,
                                             hello=hello)
            self.assertEqual((status, err), (0, ""))
            self.assertEqual([a["type"] for a in answers], ["ready", "plans", "plans"])
            for a in answers[1:]:
                (plan,) = a["plans"]
                self.assertEqual(plan["kind"], "action")
                self.assertEqual(plan["accel_mps2"], 0.0, "it holds its first speed")
                self.assertLess(plan["yaw_rate_radps"], 0.0, "it steers right, onto the lane at y = 0")

    def test_plans_follow_the_views_of_the_scenes_still_running(self):
        reset = {"type": "reset", "seed": 0, "scenes": [scene(0), scene(1)]}
        steps = [{"type": "step", "frame": 0, "views": [view(0, 0, 10, 0, 0, 5), view(1, 0, 20, 0, 0, 5)]},
                 {"type": "step", "frame": 1, "views": [view(1, 1, 20.5, 0, 0, 5)]}]
        status, answers, _ = run_serve(example(STOPPER), [reset] + steps + [{"type": "bye"}])
        self.assertEqual(status, 0)
        self.assertEqual([len(a.get("plans", [])) for a in answers], [0, 2, 1])

    def test_bench_messages_out_of_order_or_malformed_fail_with_status_2(self):
        for messages, want in [
            (STEPS, "step before any reset"),
            ([RESET, {"type": "reboot"}], "unexpected `reboot`"),
            ([RESET, {"type": "step", "frame": 0, "views": {}}], "`views`"),
            ([{"type": "reset", "seed": "x", "scenes": []}], "`seed`"),
            ([{"type": "reset", "seed": 1, "scenes": [{"id": "no slot"}]}], "`slot`"),
            ([RESET, BENCH_HELLO], "unexpected `hello`"),
        ]:
            with self.subTest(want=want):
                status, _, err = run_serve(example(CRUISE), messages)
                self.assertEqual(status, 2)
                self.assertIn("protocol error", err)
                self.assertIn(want, err)
                self.assertEqual(err.count("\n"), 1, "one line: " + err)

    def test_bytes_that_are_no_message_fail_with_status_2(self):
        wire = json.dumps(BENCH_HELLO).encode() + b"\n" + b"\x00this is not a message\n"
        err = io.StringIO()
        self.assertEqual(serve(example(CRUISE), io.BytesIO(wire), io.BytesIO(), stderr=err), 2)
        self.assertIn("over the limit", err.getvalue())
        err = io.StringIO()
        self.assertEqual(serve(example(CRUISE), io.BytesIO(wire), io.BytesIO(), framing="jsonl", stderr=err), 2)
        self.assertIn("not valid JSON", err.getvalue())

    def test_wrong_plans_from_the_planner_fail_before_anything_is_sent(self):
        class Bad(Planner):
            def __init__(self, plans):
                super().__init__()
                self.plans = plans

            def plan(self, views):
                return self.plans
        for plans, want in [
            ([], "0 plans for 1 views"),
            ([{"kind": "brake"}], "kind must be"),
            ([action(0, 0), action(0, 0)], "2 plans for 1 views"),
            ([{"kind": "action", "accel_mps2": float("nan"), "yaw_rate_radps": 0.0}], "finite"),
            ([{"kind": "trajectory", "poses": [[1.0, 2.0]]}], "(x, y, yaw)"),
            (None, "list of plans"),
        ]:
            with self.subTest(want=want):
                status, answers, err = run_serve(Bad(plans), [RESET, STEPS[0]])
                self.assertEqual(status, 2)
                self.assertEqual([a["type"] for a in answers], ["ready"])
                self.assertIn(want, err)

    def test_a_planner_that_raises_fails_with_status_1_and_its_traceback(self):
        class Broken(Planner):
            def plan(self, views):
                raise KeyError("lanes")
        status, _, err = run_serve(Broken(), [RESET, STEPS[0]])
        self.assertEqual(status, 1)
        self.assertIn("Traceback", err)
        self.assertTrue(err.rstrip().splitlines()[-1].startswith("bench-planner: Broken.plan() raised KeyError"), err)


class ExamplesTest(unittest.TestCase):
    """The examples behave as their doc strings say."""

    def test_cruise_follows_the_route_and_stopper_the_nearest_lane(self):
        # Between lane 1 (y = 0, the route) and lane 3 (y = 3.5), a little nearer lane 3.
        steps = [{"type": "step", "frame": 0, "views": [view(0, 0, 20.0, 2.0, 0.0, 10.0)]}]
        _, cruise, _ = run_serve(example(CRUISE), [RESET] + steps)
        _, stopper, _ = run_serve(example(STOPPER), [RESET] + steps)
        self.assertLess(cruise[1]["plans"][0]["yaw_rate_radps"], 0.0)
        self.assertGreater(stopper[1]["plans"][0]["yaw_rate_radps"], 0.0)

    def test_stopper_brakes_for_a_red_light_and_a_car_ahead_but_not_on_a_free_road(self):
        def accel(v):
            _, answers, _ = run_serve(example(STOPPER), [RESET, {"type": "step", "frame": 0, "views": [v]}])
            return answers[1]["plans"][0]["accel_mps2"]
        self.assertGreater(accel(view(0, 0, 10.0, 0.0, 0.0, 8.0)), 0.0)
        self.assertLess(accel(view(0, 0, 90.0, 0.0, 0.0, 10.0, lights=[{"lane": 1, "state": "red"}])), -1.0)
        self.assertGreater(accel(view(0, 0, 80.0, 0.0, 0.0, 10.0, lights=[{"lane": 1, "state": "green"}])), 0.0)
        self.assertLess(accel(view(0, 0, 10.0, 0.0, 0.0, 10.0, agents=[agent(7, 25.0, 0.3)])), -1.0)
        self.assertGreater(accel(view(0, 0, 10.0, 0.0, 0.0, 10.0, agents=[agent(7, 25.0, 3.5)])), 0.0)

    def test_cruise_starts_a_standing_ego_and_goes_straight_off_the_map(self):
        steps = [{"type": "step", "frame": 0, "views": [view(0, 0, 10.0, 40.0, 0.3, 0.0)]}]
        _, answers, _ = run_serve(example(CRUISE), [RESET] + steps)
        self.assertEqual(answers[1]["plans"], [action(1.5, 0.0)])


class ProcessTest(unittest.TestCase):
    """`python -m bench_planner FILE` as bench runs it."""

    def test_cruise_over_msgpack(self):
        bench = FakeBench("examples/python/cruise.py")
        self.assertEqual(bench.hello(), {"type": "hello", "protocol": 1, "name": "python-cruise",
                                         "framing": "msgpack", "observation": "state"})
        self.assertEqual(bench.ask(RESET), {"type": "ready"})
        for step in STEPS:
            (plan,) = bench.ask(step)["plans"]
            self.assertEqual(plan["kind"], "action")
            self.assertEqual(plan["accel_mps2"], 0.0)
            self.assertLess(plan["yaw_rate_radps"], 0.0)
        self.assertEqual(bench.finish(), (0, ""))

    def test_stopper_over_forced_jsonl_with_its_old_name(self):
        bench = FakeBench(STOPPER, "--framing", "jsonl")
        reply = bench.hello()
        self.assertEqual((reply["name"], reply["framing"]), ("python-lane-idm", "jsonl"))
        self.assertEqual(bench.ask(RESET), {"type": "ready"})
        for step in STEPS:
            self.assertEqual(len(bench.ask(step)["plans"]), 1)
        self.assertEqual(bench.finish(), (0, ""))

    def test_stopper_answers_constant_actions_and_crashes_on_request(self):
        bench = FakeBench(STOPPER, "--constant")
        bench.hello()
        bench.ask(RESET)
        self.assertEqual(bench.ask(STEPS[0])["plans"], [action(0.0, 0.0)])
        self.assertEqual(bench.finish()[0], 0)
        bench = FakeBench(STOPPER, "--fault", "crash")
        bench.hello()
        bench.ask(RESET)
        self.assertEqual(len(bench.ask(STEPS[0])["plans"]), 1)
        self.assertIsNone(bench.ask({"type": "step", "frame": 5, "views": [view(0, 5, 12.0, 0.0, 0.0, 8.0)]}))
        status, err = bench.wait()
        self.assertEqual(status, 3)
        self.assertIn("crashing on purpose", err)

    def test_stopper_faults_that_write_bad_answers(self):
        two = [scene(0), scene(1)]
        frame5 = {"type": "step", "frame": 5, "views": [view(0, 5, 12, 0, 0, 8), view(1, 5, 30, 0, 0, 8)]}
        bench = FakeBench(STOPPER, "--fault", "wrong-batch")
        bench.hello()
        bench.ask({"type": "reset", "seed": 1, "scenes": two})
        self.assertEqual(len(bench.ask(frame5)["plans"]), 1, "one plan for two views")
        bench.kill()
        bench = FakeBench(STOPPER, "--fault", "garbage", "--framing", "jsonl")
        bench.hello()
        bench.ask({"type": "reset", "seed": 1, "scenes": two})
        bench.send(frame5)
        self.assertEqual(bench.proc.stdout.readline(), b"\x00this is not a message\n")
        bench.kill()

    def test_a_print_in_a_planner_goes_to_stderr_and_a_bad_message_ends_it(self):
        with tempfile.TemporaryDirectory() as tmp:
            path = os.path.join(tmp, "chatty.py")
            with open(path, "w") as f:
                f.write(textwrap.dedent("""\
                    from bench_planner import Planner, action

                    class Chatty(Planner):
                        name = "chatty"

                        def plan(self, views):
                            print("planning", len(views), "views")
                            return [action(0.5, 0.0) for _ in views]
                    """))
            bench = FakeBench(path)
            bench.hello()
            bench.ask(RESET)
            self.assertEqual(bench.ask(STEPS[0])["plans"], [action(0.5, 0.0)])
            bench.send({"type": "step", "frame": 1})
            self.assertIsNone(bench.receive())
            status, err = bench.wait()
            self.assertEqual(status, 2)
            self.assertIn("planning 1 views", err)
            self.assertIn("protocol error: step: field `views`", err)

    def test_a_hello_it_cannot_answer_ends_it_with_status_2(self):
        bench = FakeBench(CRUISE)
        bench.proc.stdin.write(json.dumps(dict(BENCH_HELLO, protocol=9)).encode() + b"\n")
        bench.proc.stdin.flush()
        status, err = bench.wait()
        self.assertEqual(status, 2)
        self.assertIn("bench speaks protocol 9", err)


if __name__ == "__main__":
    unittest.main()
