"""The controller line protocol (``docs/protocol.md``): command lines, the host-side streamer
with its safe stop, and a simulated controller.

The protocol is ASCII lines ending in ``\\n`` (a ``\\r`` before it is ignored), stop-and-wait:

* host ``HELLO contiplan 1 CABLES <nN> RATE <Hz> COUNT <n> VALUES <changes|lengths>``,
  controller ``READY ...`` (or ``ERR <text>``);
* per control tick, host ``CMD <seq> <t> <v_1> ... <v_nN>`` (seq = 0, 1, ...; t [s]; values
  [mm], segment-major order; the layout is a configurable template), controller ``ACK <seq>``;
  the host sends the next command only once this one is acknowledged;
* a robot on an insertion stage adds ``STAGE 1`` to the greeting and its stage
  position s [mm] after the cable values of every command (``CMD <seq> <t> <v_1> ...
  <v_nN> <s>``); nothing changes for robots without one;
* host ``END <n>``, controller ``DONE <n>``.

Controller lines starting with ``#`` are comments and are ignored. The stream stops safely on
a missing acknowledgement within the timeout, an ``ERR`` reply, an unexpected reply or a
closed port: no further command is sent, a best-effort ``STOP`` line tells the controller
to hold (unless the port is gone), and the result names the last acknowledged command.

Ports are anything with ``read``/``write`` (a pyserial port, a pseudo-terminal's master as
a file): :class:`LineChannel` frames lines and times out reads with ``select`` on the port's
file descriptor when it has one, else with the port's own ``timeout``.

One module a job: :mod:`~contiplan.control.stream.channel` (lines over a port),
:mod:`~contiplan.control.stream.protocol` (the lines), :mod:`~contiplan.control.stream.host` (the
streamer), :mod:`~contiplan.control.stream.controller` (the simulated controller).
"""

from contiplan.control.stream.channel import MAX_LINE, LineChannel, LinkClosed
from contiplan.control.stream.controller import (
    ActuatorModel,
    ControllerReport,
    Faults,
    ReceivedCommand,
    SimulatedController,
)
from contiplan.control.stream.host import Streamer, StreamResult, StreamStatus
from contiplan.control.stream.protocol import (
    DEFAULT_STAGE_TEMPLATE,
    DEFAULT_TEMPLATE,
    PROTOCOL_VERSION,
    VALUE_DECIMALS,
    VALUE_KINDS,
    check_template,
    command_line,
    command_lines,
    default_template,
    greeting,
    template_fields,
)

__all__ = [
    "DEFAULT_STAGE_TEMPLATE",
    "DEFAULT_TEMPLATE",
    "MAX_LINE",
    "PROTOCOL_VERSION",
    "VALUE_DECIMALS",
    "VALUE_KINDS",
    "ActuatorModel",
    "ControllerReport",
    "Faults",
    "LineChannel",
    "LinkClosed",
    "ReceivedCommand",
    "SimulatedController",
    "StreamResult",
    "StreamStatus",
    "Streamer",
    "check_template",
    "command_line",
    "command_lines",
    "default_template",
    "greeting",
    "template_fields",
]
