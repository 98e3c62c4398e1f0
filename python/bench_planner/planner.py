"""The planner side of the protocol: the :class:`Planner` base class and its plans."""

import math
from numbers import Real


class Planner:
    """A planner bench runs in another process (``--planners "exec:bench-planner FILE"``).

    Subclass it, set :attr:`name` and implement :meth:`plan` (and :meth:`reset` where the
    planner keeps state per scene); ``bench-planner FILE`` (or :func:`bench_planner.serve`)
    then answers bench for it. Messages are plain dicts and lists with the field names of
    ``docs/protocol.md``; units are SI (metres, seconds, radians, m/s, m/s²), positions in
    world coordinates.

    One process serves one work unit of bench: a planner, a seed and a series of batches; each
    batch starts with :meth:`reset` and goes on with one :meth:`plan` per lockstep frame.
    """

    name = None
    """The name sent in the handshake (free text; bench reports it). ``None``: the class name."""

    framing = None
    """The framing chosen at the handshake, ``"msgpack"`` or ``"jsonl"`` (set by ``serve``)."""

    def __init__(self):
        self.seed = None
        self.scenes = {}

    @classmethod
    def from_args(cls, args):
        """The planner for the command line options ``args`` (a list of strings: what
        ``bench-planner`` does not read itself). This one takes none; override it to take
        some, e.g. with :mod:`argparse`."""
        if args:
            raise SystemExit("bench-planner: %s takes no options, got %s" % (cls.__name__, " ".join(args)))
        return cls()

    def reset(self, seed, scenes):
        """A new batch of scenes starts.

        ``seed`` is the run's seed (an int). ``scenes`` holds one dict per batch slot:
        ``slot``, ``id``, ``dt_s`` (the simulation step, s), ``ego_length_m``,
        ``ego_width_m``, ``lanes``, ``crosswalks``, ``route`` (the lane ids the logged ego
        drives through, in order; ``[]`` under ``--route off``) and ``goal`` (the logged ego's
        last pose ``{x, y, yaw, speed}``, or ``None``). A lane is ``{id, centerline: [[x, y],
        …], successors, left_neighbours, right_neighbours, traffic_control ("none", "signal",
        "stop" or "yield"), in_junction, speed_limit_mps (or None)}``; a crosswalk is a
        polygon ``[[x, y], …]``.

        This one keeps them as ``self.seed`` and ``self.scenes`` (a dict by slot); an override
        should call it or keep what it needs itself.
        """
        self.seed = seed
        self.scenes = {scene["slot"]: scene for scene in scenes}

    def plan(self, views):
        """The plans for one lockstep frame: one per view, in the order of ``views``.

        Each view is ``{slot, frame, ego: {x, y, yaw, speed}, agents: [{id, kind, x, y, yaw,
        length, width, vx, vy}, …], lights: [{lane, state}, …]}`` for a scene still running
        (scenes end at different frames: match a view to its scene by ``slot``). ``kind`` is
        one of car, bus, truck, cyclist, pedestrian, other; a light's ``state`` one of red,
        yellow, green, unknown.

        Return a list of :func:`action` or :func:`trajectory` plans.
        """
        raise NotImplementedError("%s must implement plan(views)" % type(self).__name__)


def _number(value, what):
    if isinstance(value, bool) or not isinstance(value, Real):
        raise TypeError("%s must be a number, not %r" % (what, value))
    value = float(value)
    if not math.isfinite(value):
        raise ValueError("%s must be finite, not %r" % (what, value))
    return value


def action(accel_mps2, yaw_rate_radps):
    """A plan that sets the ego's controls for the next step: acceleration along its heading
    (m/s²) and yaw rate (rad/s, counter-clockwise positive)."""
    return {"kind": "action", "accel_mps2": _number(accel_mps2, "accel_mps2"),
            "yaw_rate_radps": _number(yaw_rate_radps, "yaw_rate_radps")}


def trajectory(poses):
    """A plan of future poses ``[(x, y, yaw), …]`` in the ego frame (x forward, y left, metres;
    yaw in radians), one per simulation step; bench turns the first into an action by the
    inverse dynamics."""
    out = []
    for i, pose in enumerate(poses):
        if isinstance(pose, (str, bytes, dict)) or not hasattr(pose, "__len__") or len(pose) != 3:
            raise ValueError("pose %d must be (x, y, yaw), not %r" % (i, pose))
        out.append([_number(v, "pose %d %s" % (i, k)) for k, v in zip(("x", "y", "yaw"), pose)])
    if not out:
        raise ValueError("a trajectory needs at least one pose")
    return {"kind": "trajectory", "poses": out}


def check_plans(plans, n_views):
    """``plans`` as the protocol's plain dicts, checked: a list of ``n_views`` plans, each an
    action or a trajectory with finite numbers. Raises ``TypeError`` or ``ValueError``."""
    if isinstance(plans, (dict, str, bytes)) or not hasattr(plans, "__len__"):
        raise TypeError("expected a list of plans, got %s" % type(plans).__name__)
    plans = list(plans)
    if len(plans) != n_views:
        raise ValueError("%d plans for %d views" % (len(plans), n_views))
    out = []
    for i, plan in enumerate(plans):
        if not isinstance(plan, dict):
            raise TypeError("plan %d is a %s, not a dict (use action() or trajectory())" % (i, type(plan).__name__))
        kind = plan.get("kind")
        try:
            if kind == "action":
                out.append(action(plan.get("accel_mps2"), plan.get("yaw_rate_radps")))
            elif kind == "trajectory":
                poses = plan.get("poses")
                if poses is None or isinstance(poses, (str, bytes, dict)):
                    raise TypeError("poses must be a list of (x, y, yaw), not %r" % (poses,))
                out.append(trajectory(poses))
            else:
                raise ValueError("kind must be \"action\" or \"trajectory\", not %r" % (kind,))
        except (TypeError, ValueError) as e:
            raise type(e)("plan %d: %s" % (i, e)) from e
    return out
