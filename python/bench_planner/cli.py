"""``bench-planner``: serves a :class:`~bench_planner.Planner` subclass to bench on stdin/stdout.

    bench-planner PATH_OR_MODULE [--class NAME] [--framing msgpack|jsonl] [PLANNER_OPTIONS...]

PATH_OR_MODULE is a Python file (``examples/python/cruise.py``) or an importable module,
optionally with the class (``my_pkg.planners:Cruise``). The planner class is the one named by
``--class``, else the only ``Planner`` subclass the file or module defines. Options this command
does not know (and everything after ``--``) go to the class's ``from_args``.
"""

import importlib
import importlib.util
import inspect
import os
import re
import sys
import traceback

from . import __version__
from .planner import Planner
from .protocol import FRAMINGS, serve

USAGE = """\
usage: bench-planner PATH_OR_MODULE [--class NAME] [--framing msgpack|jsonl] [PLANNER_OPTIONS...]

Serves a bench_planner.Planner subclass to bench over the exec protocol on stdin/stdout, e.g.
  bench run --planners "exec:bench-planner examples/python/cruise.py" ...

  PATH_OR_MODULE       a Python file, or a module (module or module:Class) on the Python path
  --class NAME         the Planner subclass to serve (needed where the file defines several)
  --framing F          answer the handshake with F (msgpack or jsonl) instead of msgpack where
                       bench offers it; jsonl is readable, for debugging
  --                   what follows goes to the planner, as do options not listed here
  -h, --help           this help;  --version  the package version

While it serves, print() writes to stderr: stdout carries the protocol.
"""


class UsageError(Exception):
    """A command line or a planner file this command cannot serve."""


def parse_args(argv):
    """``(target, class_name, framing, planner_args)`` from the command line ``argv``."""
    target, class_name, framing, rest = None, None, None, []
    args = list(argv)
    while args:
        arg = args.pop(0)
        if arg == "--":
            rest += args
            break
        name, eq, value = arg.partition("=")
        if name in ("--class", "--framing"):
            if not eq:
                if not args:
                    raise UsageError("%s needs a value" % name)
                value = args.pop(0)
            if name == "--class":
                class_name = value
            elif value not in FRAMINGS:
                raise UsageError("--framing %s: expected one of %s" % (value, ", ".join(FRAMINGS)))
            else:
                framing = value
        elif target is None and not arg.startswith("-"):
            target = arg
        else:
            rest.append(arg)
    if target is None:
        raise UsageError("no planner given: name a Python file or a module")
    return target, class_name, framing, rest


def _load_file(path):
    if not os.path.isfile(path):
        raise UsageError("%s: no such file" % path)
    stem = re.sub(r"\W", "_", os.path.splitext(os.path.basename(path))[0])
    module_name = "_bench_planner_file_%s" % stem
    spec = importlib.util.spec_from_file_location(module_name, path)
    if spec is None or spec.loader is None:
        raise UsageError("%s: not a Python file that can be loaded" % path)
    module = importlib.util.module_from_spec(spec)
    directory = os.path.dirname(os.path.abspath(path))
    if directory not in sys.path:
        sys.path.insert(0, directory)  # as `python FILE` would, for the modules beside it
    sys.modules[module_name] = module
    spec.loader.exec_module(module)
    return module


def load_planner_class(target, class_name=None):
    """The ``Planner`` subclass that ``target`` (a file, ``module`` or ``module:Class``) names."""
    if target.endswith(".py") or os.path.isfile(target):
        module, where = _load_file(target), target
    else:
        module_name, _, in_target = target.partition(":")
        if in_target and class_name and in_target != class_name:
            raise UsageError("%s names class %s but --class says %s" % (target, in_target, class_name))
        class_name = class_name or in_target or None
        try:
            module = importlib.import_module(module_name)
        except ModuleNotFoundError as e:
            if e.name is None or not (module_name == e.name or module_name.startswith(e.name + ".")):
                raise  # the module exists, something it imports does not
            raise UsageError("%s: no such file, and no module %s to import" % (target, module_name)) from e
        where = module_name
    if class_name is not None:
        cls = getattr(module, class_name, None)
        if not (inspect.isclass(cls) and issubclass(cls, Planner)):
            raise UsageError("%s has no Planner subclass named %s" % (where, class_name))
        return cls
    found = [c for _, c in inspect.getmembers(module, inspect.isclass)
             if issubclass(c, Planner) and c is not Planner and c.__module__ == module.__name__]
    if len(found) != 1:
        names = ", ".join(c.__name__ for c in found) or "none"
        raise UsageError("%s defines %d Planner subclasses (%s): name one with --class"
                         % (where, len(found), names))
    return found[0]


def main(argv=None):
    """Runs ``bench-planner``; returns its exit status (0 after bench's ``bye``)."""
    argv = sys.argv[1:] if argv is None else list(argv)
    if not argv:
        sys.stderr.write(USAGE)
        return 2
    if argv[0] in ("-h", "--help"):
        sys.stdout.write(USAGE)
        return 0
    if argv[0] == "--version":
        sys.stdout.write("bench-planner %s\n" % __version__)
        return 0
    stdin, stdout = sys.stdin.buffer, sys.stdout.buffer
    sys.stdout = sys.stderr  # a print() in the planner must not corrupt the protocol
    try:
        target, class_name, framing, rest = parse_args(argv)
        planner = load_planner_class(target, class_name).from_args(rest)
    except UsageError as e:
        sys.stderr.write("bench-planner: %s\n%s\n" % (e, USAGE.split("\n")[0]))
        return 2
    except Exception as e:  # the planner's own code failed while loading
        traceback.print_exc()
        sys.stderr.write("bench-planner: loading %s failed: %s: %s\n" % (target, type(e).__name__, e))
        return 1
    return serve(planner, stdin, stdout, framing=framing)
