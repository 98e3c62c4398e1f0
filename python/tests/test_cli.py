"""The command line: its options, finding the Planner subclass, and the plan helpers."""

import contextlib
import io
import os
import sys
import tempfile
import textwrap
import unittest

import bench_planner
from bench_planner import Planner, action, check_plans, trajectory
from bench_planner.cli import UsageError, load_planner_class, main, parse_args

from support import CRUISE, STOPPER


def write(directory, name, text):
    path = os.path.join(directory, name)
    with open(path, "w") as f:
        f.write(textwrap.dedent(text))
    return path


class ParseArgsTest(unittest.TestCase):
    def test_options_and_the_rest_for_the_planner(self):
        self.assertEqual(parse_args(["p.py"]), ("p.py", None, None, []))
        self.assertEqual(parse_args(["p.py", "--class", "A", "--framing", "jsonl"]), ("p.py", "A", "jsonl", []))
        self.assertEqual(parse_args(["--framing=msgpack", "m:B", "--fault", "crash", "--", "--class", "x"]),
                         ("m:B", None, "msgpack", ["--fault", "crash", "--class", "x"]))

    def test_bad_command_lines_are_usage_errors(self):
        for argv, want in [([], "no planner"), (["p.py", "--framing", "xml"], "xml"), (["p.py", "--class"], "value")]:
            with self.subTest(argv=argv), self.assertRaises(UsageError) as ctx:
                parse_args(argv)
            self.assertIn(want, str(ctx.exception))

    def test_help_and_version(self):
        out = io.StringIO()
        with contextlib.redirect_stdout(out):
            self.assertEqual(main(["--help"]), 0)
            self.assertEqual(main(["--version"]), 0)
        self.assertIn("usage: bench-planner PATH_OR_MODULE", out.getvalue())
        self.assertIn(bench_planner.__version__, out.getvalue())


class LoadTest(unittest.TestCase):
    def setUp(self):
        self.tmp = tempfile.TemporaryDirectory()
        self.addCleanup(self.tmp.cleanup)
        self.dir = self.tmp.name

    def test_the_examples_have_one_planner_each(self):
        self.assertEqual(load_planner_class(CRUISE).name, "python-cruise")
        self.assertEqual(load_planner_class(STOPPER).name, "python-lane-idm")

    def test_one_subclass_is_found_imported_ones_do_not_count_and_several_need_class(self):
        write(self.dir, "base_lib.py", """\
            from bench_planner import Planner
            class Base(Planner):
                name = "base"
            """)
        one = write(self.dir, "one.py", """\
            from base_lib import Base
            class Mine(Base):
                name = "mine"
            """)
        self.assertEqual(load_planner_class(one).name, "mine")
        two = write(self.dir, "two.py", """\
            from bench_planner import Planner
            class A(Planner):
                pass
            class B(Planner):
                pass
            """)
        with self.assertRaisesRegex(UsageError, r"2 Planner subclasses \(A, B\): name one with --class"):
            load_planner_class(two)
        self.assertEqual(load_planner_class(two, "B").__name__, "B")
        with self.assertRaisesRegex(UsageError, "no Planner subclass named C"):
            load_planner_class(two, "C")
        none = write(self.dir, "none.py", "x = 1\n")
        with self.assertRaisesRegex(UsageError, r"0 Planner subclasses \(none\)"):
            load_planner_class(none)
        with self.assertRaisesRegex(UsageError, "no such file"):
            load_planner_class(os.path.join(self.dir, "missing.py"))

    def test_a_module_and_module_colon_class(self):
        write(self.dir, "my_planners_mod.py", """\
            from bench_planner import Planner
            class Fast(Planner):
                name = "fast"
            class Slow(Planner):
                name = "slow"
            """)
        sys.path.insert(0, self.dir)
        self.addCleanup(sys.path.remove, self.dir)
        self.assertEqual(load_planner_class("my_planners_mod:Slow").name, "slow")
        self.assertEqual(load_planner_class("my_planners_mod", "Fast").name, "fast")
        with self.assertRaisesRegex(UsageError, "but --class says"):
            load_planner_class("my_planners_mod:Slow", "Fast")
        with self.assertRaisesRegex(UsageError, "no module no_such_planner_module"):
            load_planner_class("no_such_planner_module:X")

    def test_a_planner_that_takes_no_options_refuses_them(self):
        with self.assertRaises(SystemExit) as ctx:
            load_planner_class(CRUISE).from_args(["--fast"])
        self.assertIn("takes no options", str(ctx.exception))


class PlansTest(unittest.TestCase):
    def test_helpers_write_the_protocol_fields(self):
        self.assertEqual(action(1, -0.25), {"kind": "action", "accel_mps2": 1.0, "yaw_rate_radps": -0.25})
        self.assertEqual(trajectory([(1, 0, 0), [2.0, 0.5, 0.1]]),
                         {"kind": "trajectory", "poses": [[1.0, 0.0, 0.0], [2.0, 0.5, 0.1]]})
        self.assertIsInstance(action(1, 0)["accel_mps2"], float)

    def test_helpers_refuse_what_is_no_plan(self):
        for bad in [lambda: action("1", 0), lambda: action(True, 0), lambda: action(float("inf"), 0),
                    lambda: trajectory([]), lambda: trajectory([(1, 2)]), lambda: trajectory([(1, 2, None)])]:
            with self.assertRaises((TypeError, ValueError)):
                bad()

    def test_check_plans_normalises_and_counts(self):
        plans = check_plans(({"kind": "action", "accel_mps2": 0, "yaw_rate_radps": 0, "note": "x"},), 1)
        self.assertEqual(plans, [action(0.0, 0.0)])
        with self.assertRaisesRegex(ValueError, "1 plans for 2 views"):
            check_plans([action(0, 0)], 2)

    def test_the_base_class_keeps_the_scenes_by_slot_and_needs_plan(self):
        p = Planner()
        p.reset(4, [{"slot": 1, "id": "a"}, {"slot": 0, "id": "b"}])
        self.assertEqual((p.seed, sorted(p.scenes)), (4, [0, 1]))
        with self.assertRaises(NotImplementedError):
            p.plan([])


if __name__ == "__main__":
    unittest.main()
