"""Write planners for bench in Python.

bench runs a planner in another process with ``--planners "exec:COMMAND"`` and talks to it over
the exec protocol (``docs/protocol.md``). This package speaks the protocol for you:

.. code-block:: python

    from bench_planner import Planner, action

    class Coast(Planner):
        name = "coast"

        def plan(self, views):
            return [action(0.0, 0.0) for _ in views]

and ``bench run --planners "exec:bench-planner coast.py" ...`` benchmarks it.
"""

__version__ = "0.1.0"

from .planner import Planner, action, check_plans, trajectory  # noqa: E402
from .protocol import (  # noqa: E402
    FRAMINGS,
    MAX_MESSAGE_BYTES,
    PROTOCOL_VERSION,
    ProtocolError,
    choose_framing,
    decode_message,
    encode_message,
    handshake,
    read_message,
    serve,
    write_message,
)

__all__ = ["FRAMINGS", "MAX_MESSAGE_BYTES", "PROTOCOL_VERSION", "Planner", "ProtocolError", "action", "check_plans",
           "choose_framing", "decode_message", "encode_message", "handshake", "read_message", "serve", "trajectory",
           "write_message"]
