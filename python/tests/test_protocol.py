"""The codecs of both framings, reading a stream of messages, and the handshake."""

import io
import json
import struct
import unittest

import msgpack

from bench_planner import (FRAMINGS, MAX_MESSAGE_BYTES, Planner, ProtocolError, choose_framing, decode_message,
                           encode_message, handshake, read_message, write_message)

from support import BENCH_HELLO, scene, view

MESSAGES = [
    {"type": "reset", "seed": 7, "scenes": [scene(0), scene(1, route=())]},
    {"type": "step", "frame": 12, "views": [view(0, 12, 1.5, -2.25, 3.1, 9.75), view(1, 12, 0.0, 0.0, -0.5, 0.0)]},
    {"type": "plans", "plans": [{"kind": "action", "accel_mps2": -1.25, "yaw_rate_radps": 0.01},
                                {"kind": "trajectory", "poses": [[1.0, 0.0, 0.0], [2.0, 0.1, 0.05]]}]},
    {"type": "hello", "name": "ünïcode ✓", "big": 2**63 + 5, "neg": -(2**40), "none": None, "flags": [True, False]},
    {"type": "ready"},
    {"type": "bye"},
]


class CodecTest(unittest.TestCase):
    def test_every_message_round_trips_in_both_framings(self):
        for framing in FRAMINGS:
            for msg in MESSAGES:
                with self.subTest(framing=framing, type=msg["type"]):
                    wire = encode_message(msg, framing)
                    self.assertEqual(read_message(io.BytesIO(wire), framing), msg)

    def test_the_wire_formats_are_the_documented_ones(self):
        msg = MESSAGES[1]
        wire = encode_message(msg, "msgpack")
        (n,) = struct.unpack("<I", wire[:4])
        self.assertEqual(n, len(wire) - 4)
        self.assertEqual(msgpack.unpackb(wire[4:], raw=False), msg)
        self.assertIsInstance(msgpack.unpackb(wire[4:], raw=False)["views"][0]["ego"]["yaw"], float)
        line = encode_message(msg, "jsonl")
        self.assertTrue(line.endswith(b"\n") and line.count(b"\n") == 1)
        self.assertEqual(json.loads(line), msg)

    def test_a_stream_of_messages_reads_in_order_then_ends(self):
        for framing in FRAMINGS:
            stream = io.BytesIO()
            for msg in MESSAGES:
                write_message(stream, msg, framing)
            stream.seek(0)
            got = [read_message(stream, framing) for _ in MESSAGES]
            self.assertEqual(got, MESSAGES)
            self.assertIsNone(read_message(stream, framing), framing)

    def test_messages_that_do_not_decode_are_protocol_errors(self):
        cases = [
            ("jsonl", b"\x00this is not a message\n", "not valid JSON"),
            ("jsonl", b"[1, 2]\n", "not a map"),
            ("jsonl", b'{"kind": "step"}\n', "`type`"),
            ("msgpack", struct.pack("<I", 3) + b"\xc1\xc1\xc1", "not valid MessagePack"),
            ("msgpack", struct.pack("<I", 5) + b"\x81\xa1", "ends inside a message"),
            ("msgpack", b"\x05\x00", "inside a length prefix"),
            ("msgpack", struct.pack("<I", MAX_MESSAGE_BYTES + 1), "over the limit"),
            ("msgpack", b"\x00this is not a message\n", "over the limit"),
        ]
        for framing, wire, want in cases:
            with self.subTest(wire=wire[:12]):
                with self.assertRaises(ProtocolError) as ctx:
                    read_message(io.BytesIO(wire), framing)
                self.assertIn(want, str(ctx.exception))

    def test_what_cannot_be_encoded_is_a_protocol_error(self):
        with self.assertRaises(ProtocolError):
            encode_message({"type": "plans", "plans": [float("nan")]}, "jsonl")
        with self.assertRaises(ProtocolError):
            encode_message({"type": "plans", "plans": [object()]}, "msgpack")
        with self.assertRaises(ValueError):
            encode_message({"type": "bye"}, "xml")
        self.assertEqual(decode_message(b'{"type":"bye"}', "jsonl"), {"type": "bye"})


class Named(Planner):
    name = "named"


class HandshakeTest(unittest.TestCase):
    def test_msgpack_is_chosen_where_offered_else_jsonl(self):
        self.assertEqual(choose_framing(["msgpack", "jsonl"]), "msgpack")
        self.assertEqual(choose_framing(["jsonl", "msgpack"]), "msgpack")
        self.assertEqual(choose_framing(["jsonl"]), "jsonl")
        self.assertEqual(choose_framing(["msgpack", "jsonl"], forced="jsonl"), "jsonl")
        with self.assertRaisesRegex(ProtocolError, "offers no framing"):
            choose_framing(["cbor"])
        with self.assertRaisesRegex(ProtocolError, "asked for"):
            choose_framing(["jsonl"], forced="msgpack")

    def shake(self, hello, framing=None, planner=None):
        out = io.BytesIO()
        chosen = handshake(planner or Named(), io.BytesIO(json.dumps(hello).encode() + b"\n"), out, framing)
        return chosen, json.loads(out.getvalue())

    def test_the_answer_is_one_json_line_with_the_name_and_framing(self):
        chosen, reply = self.shake(BENCH_HELLO)
        self.assertEqual(chosen, "msgpack")
        self.assertEqual(reply, {"type": "hello", "protocol": 1, "name": "named", "framing": "msgpack",
                                 "observation": "state"})
        self.assertEqual(self.shake(dict(BENCH_HELLO, framings=["jsonl"]))[0], "jsonl")
        self.assertEqual(self.shake(BENCH_HELLO, framing="jsonl")[1]["framing"], "jsonl")

    def test_a_planner_without_a_name_gives_its_class_name(self):
        class Anonymous(Planner):
            pass
        self.assertEqual(self.shake(BENCH_HELLO, planner=Anonymous())[1]["name"], "Anonymous")

    def test_a_hello_this_planner_cannot_answer_is_a_protocol_error(self):
        for hello, want in [
            (dict(BENCH_HELLO, protocol=2), "protocol 2"),
            (dict(BENCH_HELLO, observations=["vectorized"]), "observations"),
            (dict(BENCH_HELLO, type="reset"), "hello first"),
            (dict(BENCH_HELLO, framings="msgpack"), "not a list"),
        ]:
            with self.subTest(want=want), self.assertRaises(ProtocolError) as ctx:
                self.shake(hello)
            self.assertIn(want, str(ctx.exception))


if __name__ == "__main__":
    unittest.main()
