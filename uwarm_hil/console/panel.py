"""The operator panel's commands, carried out by `uwarm-hil operator`'s own code.

ESTOP goes out at once on the console's own bus (``OperatorLink.send``: the tool's frame,
never a key), and its outcome is read from the console's decoded status stream: one click,
no queue behind a slower command.  Every other command runs ``operator.execute`` on a bus of
its own (as a separate `uwarm-hil operator` process would: no backlog, its own challenge and
verdict reads), one at a time, with the key when one is configured; the key stays here.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from typing import Any

import can

from uwarm_common.codec import Codec
from uwarm_common.law_ids import LAW_WIRE_IDS
from uwarm_common.protocol import OpCommand
from uwarm_hil.bus.operator import COMMANDS, EXPECTED, OperatorLink, execute

PANEL = ("enable", "disable", "estop", "reset", "select-law", "start-trajectory",
         "stop-trajectory")


class CommandError(ValueError):
    """A request the panel refuses before anything is sent (its reason goes to the page)."""


class Panel:
    def __init__(self, bus: can.BusABC, codec: Codec, key: bytes | None,
                 open_bus: Callable[[], can.BusABC], state_of: Callable[[], str],
                 timeout: float = 1.0) -> None:
        """``bus``: the console's (ESTOP is sent on it); ``open_bus``: a fresh bus for each
        other command; ``state_of``: the controller state the console decoded last."""
        self.codec, self.key, self.timeout = codec, key, timeout
        self._estop_link = OperatorLink(bus, codec, None)  # ESTOP never carries a MAC
        self._estop_lock = threading.Lock()  # send() bumps the link's counter
        self._open_bus, self._state_of = open_bus, state_of
        self._one_at_a_time = threading.Lock()
        self.history: list[dict[str, Any]] = []

    @staticmethod
    def parse(request: dict[str, Any]) -> tuple[OpCommand, int]:
        name = request.get("command")
        if name not in PANEL:
            raise CommandError(f"unknown command {name!r}; one of {', '.join(PANEL)}")
        law = request.get("law", "smc")
        if law not in LAW_WIRE_IDS:
            raise CommandError(f"unknown law {law!r}; one of {', '.join(sorted(LAW_WIRE_IDS))}")
        return COMMANDS[name], LAW_WIRE_IDS[law]

    def send_estop(self) -> float:
        """ESTOP's frame, at once (the server calls this in its request handler, before any
        thread hand-off); the time it went out."""
        with self._estop_lock:
            self._estop_link.send(OpCommand.ESTOP)
        return time.time()

    def run(self, command: OpCommand, law: int, sent_at: float | None = None
            ) -> dict[str, Any]:
        """Blocking (a worker thread): the command's exit code and the tool's lines.  ESTOP:
        sent here unless ``sent_at`` says it went out already."""
        t0 = time.time() if sent_at is None else sent_at
        lines: list[str] = []
        if command == OpCommand.ESTOP:
            if sent_at is None:
                self.send_estop()
            code = self._estop(lines)
        else:
            with self._one_at_a_time:
                bus = self._open_bus()
                try:
                    link = OperatorLink(bus, self.codec, self.key)
                    code = execute(link, command, law, self.timeout,
                                   say=lambda line, _err: lines.append(line))
                finally:
                    bus.shutdown()
        result = {"command": command.name, "rc": code, "lines": lines, "sent_at": t0,
                  "took_s": round(time.time() - t0, 3)}
        self.history.append(result)
        return result

    def _estop(self, lines: list[str]) -> int:
        lines.append("sent estop")
        deadline = time.monotonic() + self.timeout
        while time.monotonic() < deadline:
            if self._state_of() == EXPECTED[OpCommand.ESTOP].name:
                lines.append("controller: ESTOP")
                return 0
            time.sleep(0.005)
        lines.append(f"ESTOP: no CONTROLLER_STATUS in ESTOP within {self.timeout:g} s: not "
                     f"confirmed (the controller says {self._state_of()})")
        return 0  # as the tool: an unconfirmed ESTOP is not a refusal
