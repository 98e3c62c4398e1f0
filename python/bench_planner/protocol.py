"""The bench planner protocol, version 1 (``docs/protocol.md`` in the bench repository).

bench starts the planner, writes to its stdin and reads its stdout. The handshake is one JSON
object per line both ways; after it, every message uses the framing the planner chose:

- ``msgpack``: a u32 little-endian byte length, then one MessagePack map with string keys;
- ``jsonl``: one JSON object per line.

Messages are plain dicts with the protocol's field names (``{"type": "step", "frame": 3,
"views": [...]}``). This module holds the codecs of both framings, the handshake and
:func:`serve`, the loop that answers bench on behalf of a :class:`~bench_planner.Planner`.
"""

import json
import struct
import sys
import traceback

import msgpack

from .planner import check_plans

PROTOCOL_VERSION = 1
"""The protocol version spoken here."""

FRAMINGS = ("msgpack", "jsonl")
"""The framings this package speaks, in order of preference."""

OBSERVATION = "state"
"""The only observation version 1 knows: the state as dicts."""

MAX_MESSAGE_BYTES = 256 << 20
"""Largest message in either framing, bytes (bench's limit too)."""

_LENGTH = struct.Struct("<I")


class ProtocolError(Exception):
    """A message that breaks the protocol: undecodable, out of order, or missing a field."""


# --- codecs ----------------------------------------------------------------------------------


def _check_framing(framing):
    if framing not in FRAMINGS:
        raise ValueError("unknown framing %r (expected one of %s)" % (framing, ", ".join(FRAMINGS)))


def encode_message(msg, framing):
    """``msg`` (a dict) as the bytes ``framing`` puts on the wire, framing included."""
    _check_framing(framing)
    if framing == "jsonl":
        try:
            text = json.dumps(msg, separators=(",", ":"), allow_nan=False)
        except (TypeError, ValueError) as e:
            raise ProtocolError("cannot encode the %s message as JSON: %s" % (_type_of(msg), e)) from e
        return text.encode("utf-8") + b"\n"
    try:
        body = msgpack.packb(msg, use_bin_type=True)
    except (TypeError, ValueError, OverflowError) as e:
        raise ProtocolError("cannot encode the %s message as MessagePack: %s" % (_type_of(msg), e)) from e
    if len(body) > MAX_MESSAGE_BYTES:
        raise ProtocolError("the %s message is %d bytes, over the limit of %d"
                            % (_type_of(msg), len(body), MAX_MESSAGE_BYTES))
    return _LENGTH.pack(len(body)) + body


def decode_message(body, framing):
    """One message from its body (a JSON line, or a MessagePack map without its length prefix).

    Raises :class:`ProtocolError` unless the body decodes to a map with a string ``type``.
    """
    _check_framing(framing)
    if framing == "jsonl":
        try:
            msg = json.loads(body)
        except (ValueError, UnicodeDecodeError) as e:
            raise ProtocolError("a message is not valid JSON: %s (it starts %r)" % (e, bytes(body[:40]))) from e
    else:
        try:
            msg = msgpack.unpackb(body, raw=False)
        except Exception as e:  # msgpack raises several kinds, none of them a planner's business
            raise ProtocolError("a message is not valid MessagePack: %s (it starts %r)" % (e, bytes(body[:40]))) from e
    if not isinstance(msg, dict):
        raise ProtocolError("a message is a %s, not a map" % type(msg).__name__)
    if not isinstance(msg.get("type"), str):
        raise ProtocolError("a message has no string field `type`: %s" % _preview(msg))
    return msg


def _read_exact(stream, n):
    chunks, left = [], n
    while left:
        chunk = stream.read(left)
        if not chunk:
            break
        chunks.append(chunk)
        left -= len(chunk)
    return b"".join(chunks)


def _read_line(stream):
    line = stream.readline(MAX_MESSAGE_BYTES + 1)
    if len(line) > MAX_MESSAGE_BYTES:
        raise ProtocolError("a line is longer than the limit of %d bytes" % MAX_MESSAGE_BYTES)
    return line


def read_message(stream, framing):
    """The next message on the binary ``stream``, or ``None`` where it ends between messages."""
    _check_framing(framing)
    if framing == "jsonl":
        line = _read_line(stream)
        return decode_message(line, framing) if line else None
    head = _read_exact(stream, 4)
    if not head:
        return None
    if len(head) < 4:
        raise ProtocolError("the input ends inside a length prefix (%d of 4 bytes)" % len(head))
    (n,) = _LENGTH.unpack(head)
    if n > MAX_MESSAGE_BYTES:
        raise ProtocolError("a length prefix says %d bytes, over the limit of %d" % (n, MAX_MESSAGE_BYTES))
    body = _read_exact(stream, n)
    if len(body) < n:
        raise ProtocolError("the input ends inside a message (%d of %d bytes)" % (len(body), n))
    return decode_message(body, framing)


def write_message(stream, msg, framing):
    """Writes ``msg`` to the binary ``stream`` in ``framing`` and flushes it."""
    stream.write(encode_message(msg, framing))
    stream.flush()


# --- the handshake ---------------------------------------------------------------------------


def choose_framing(offered, forced=None):
    """The framing to answer bench's ``hello`` with: ``forced`` if given (it must be offered),
    else ``msgpack`` where offered, else ``jsonl``."""
    if not isinstance(offered, (list, tuple)):
        raise ProtocolError("hello: `framings` is not a list: %r" % (offered,))
    if forced is not None:
        _check_framing(forced)
        if forced not in offered:
            raise ProtocolError("hello: framing %r was asked for (--framing) but bench offers %s"
                                % (forced, list(offered)))
        return forced
    for framing in FRAMINGS:
        if framing in offered:
            return framing
    raise ProtocolError("hello: bench offers no framing this planner speaks: %s (known: %s)"
                        % (list(offered), ", ".join(FRAMINGS)))


def planner_name(planner):
    """The name ``planner`` gives in the handshake: its ``name``, else its class's name."""
    name = getattr(planner, "name", None)
    if name is None or name == "":
        return type(planner).__name__
    if not isinstance(name, str):
        raise TypeError("%s.name must be a string, not %s" % (type(planner).__name__, type(name).__name__))
    return name


def handshake(planner, stdin, stdout, framing=None):
    """Reads bench's ``hello`` line from ``stdin``, answers it on ``stdout`` and returns the
    framing chosen (see :func:`choose_framing`)."""
    line = _read_line(stdin)
    if not line:
        raise ProtocolError("the input ended before bench's hello")
    hello = decode_message(line, "jsonl")
    if hello["type"] != "hello":
        raise ProtocolError("expected bench's hello first, got a `%s` message" % hello["type"])
    if hello.get("protocol") != PROTOCOL_VERSION:
        raise ProtocolError("hello: bench speaks protocol %r, this planner %d"
                            % (hello.get("protocol"), PROTOCOL_VERSION))
    chosen = choose_framing(hello.get("framings"), framing)
    observations = hello.get("observations")
    if not isinstance(observations, list) or OBSERVATION not in observations:
        raise ProtocolError("hello: bench offers observations %r, this planner needs %r" % (observations, OBSERVATION))
    write_message(stdout, {"type": "hello", "protocol": PROTOCOL_VERSION, "name": planner_name(planner),
                           "framing": chosen, "observation": OBSERVATION}, "jsonl")
    return chosen


# --- the session -----------------------------------------------------------------------------


def _binary(stream):
    return getattr(stream, "buffer", stream)


def _type_of(msg):
    return "`%s`" % msg.get("type") if isinstance(msg, dict) else "a"


def _preview(value, n=120):
    text = repr(value)
    return text if len(text) <= n else text[:n] + "…"


def _field(msg, key, kinds, what):
    value = msg.get(key)
    if not isinstance(value, kinds) or isinstance(value, bool):
        raise ProtocolError("%s: field `%s` is %s, expected %s" % (msg["type"], key, _preview(value, 60), what))
    return value


class _PlannerFailed(Exception):
    def __init__(self, method, error):
        super().__init__(method)
        self.method, self.error = method, error


def _call(method, *args):
    try:
        return method(*args)
    except (ProtocolError, _PlannerFailed):
        raise
    except Exception as e:
        raise _PlannerFailed(method.__name__, e) from e


def _session(planner, stdin, stdout, framing):
    framing = handshake(planner, stdin, stdout, framing)
    planner.framing = framing
    reset = False
    while True:
        msg = read_message(stdin, framing)
        if msg is None or msg["type"] == "bye":
            return
        kind = msg["type"]
        if kind == "reset":
            seed = _field(msg, "seed", int, "an integer")
            scenes = _field(msg, "scenes", list, "a list of scenes")
            for scene in scenes:
                if not isinstance(scene, dict) or not isinstance(scene.get("slot"), int):
                    raise ProtocolError("reset: a scene is not a map with an integer `slot`: %s" % _preview(scene))
            _call(planner.reset, seed, scenes)
            reset = True
            write_message(stdout, {"type": "ready"}, framing)
        elif kind == "step":
            if not reset:
                raise ProtocolError("step before any reset")
            _field(msg, "frame", int, "an integer")
            views = _field(msg, "views", list, "a list of views")
            plans = _call(planner.plan, views)
            try:
                plans = check_plans(plans, len(views))
            except (TypeError, ValueError) as e:
                raise ProtocolError("the plans %s.plan() returned for frame %d: %s"
                                    % (type(planner).__name__, msg["frame"], e)) from e
            write_message(stdout, {"type": "plans", "plans": plans}, framing)
        else:
            raise ProtocolError("unexpected `%s` message%s" % (kind, "" if reset else " before any reset"))


def serve(planner, stdin=None, stdout=None, framing=None, stderr=None):
    """Answers bench on behalf of ``planner`` until ``bye`` (or the end of ``stdin``).

    ``stdin`` and ``stdout`` are binary streams (a text stream's ``buffer`` is used; the defaults
    are the process's own). ``framing`` forces ``"msgpack"`` or ``"jsonl"``; by default msgpack
    is chosen where bench offers it. ``reset`` is answered by ``ready`` after
    ``planner.reset(seed, scenes)``, each ``step`` by the list that ``planner.plan(views)``
    returns, checked (one plan per view, finite numbers) before it is sent.

    Returns the exit status: 0 after ``bye``; 2 on a protocol violation (a message that does not
    decode, is out of order, lacks a field, or plans that do not fit the views); 1 where the
    planner raised. Each failure is one line on ``stderr`` (after the traceback for a planner
    error), which bench keeps as the reason of the failed scenes.
    """
    stdin = _binary(sys.stdin if stdin is None else stdin)
    stdout = _binary(sys.stdout if stdout is None else stdout)
    stderr = sys.stderr if stderr is None else stderr
    try:
        _session(planner, stdin, stdout, framing)
    except ProtocolError as e:
        stderr.write("bench-planner: protocol error: %s\n" % e)
        stderr.flush()
        return 2
    except _PlannerFailed as e:
        traceback.print_exception(type(e.error), e.error, e.error.__traceback__, file=stderr)
        stderr.write("bench-planner: %s.%s() raised %s: %s\n"
                     % (type(planner).__name__, e.method, type(e.error).__name__, e.error))
        stderr.flush()
        return 1
    except BrokenPipeError:
        stderr.write("bench-planner: bench closed the pipe while the planner was answering\n")
        stderr.flush()
        return 2
    return 0


__all__ = ["FRAMINGS", "MAX_MESSAGE_BYTES", "OBSERVATION", "PROTOCOL_VERSION", "ProtocolError", "choose_framing",
           "decode_message", "encode_message", "handshake", "planner_name", "read_message", "serve", "write_message"]
