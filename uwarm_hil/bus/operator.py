"""The OPERATOR node's link: a command sent (authenticated with a key: challenge, answer,
verdict), and what the nodes answered."""

from __future__ import annotations

import os
import sys
import time
from collections.abc import Callable

import can

from uwarm_common.codec import Codec, Receiver, Status
from uwarm_common.law_ids import law_name
from uwarm_common.protocol import (
    AUTHENTICATED_COMMANDS,
    OpCommand,
    OpTarget,
    Refusal,
    State,
)
from uwarm_common.secoc import KEY_ENV, make_command
from uwarm_common.verdict import VerdictFrames

NONCE_LIFETIME_S = 1.0  # a node's nonce expires this long after it was drawn (secoc)
BACKLOG_S = 0.2  # a challenge/status frame received longer ago than this is skipped
CHALLENGE = {OpTarget.CONTROLLER: ("CONTROLLER_CHALLENGE", "CtrlChallenge"),
             OpTarget.PLANT: ("PLANT_CHALLENGE", "PlantChallenge")}
VERDICT = {OpTarget.CONTROLLER: "CONTROLLER_VERDICT", OpTarget.PLANT: "PLANT_VERDICT"}
PLANT_LATCHES = ("Estopped", "WatchdogLatched", "Conflict", "EpochChanged")
STALE_TRIES = 2  # answers per node when the first was too late for its nonce (STALE_NONCE)


class OperatorLink:
    def __init__(self, bus: can.BusABC, codec: Codec, key: bytes | None = None) -> None:
        self.bus, self.codec, self.key = bus, codec, key
        self.op = codec["OPERATOR_COMMAND"]
        # a fresh random counter start per call: two invocations do not emit the same bytes
        self.counter = int.from_bytes(os.urandom(1), "little") % self.op.counter_modulus
        self.rx = {name: Receiver(codec[name], None) for name in
                   ("CONTROLLER_CHALLENGE", "PLANT_CHALLENGE", "CONTROLLER_STATUS")}
        self.state: State | None = None
        self.law: str | None = None
        self.refusal: Refusal | None = None  # the last CONTROLLER_CHALLENGE's, since status()
        self.verdicts = {t: VerdictFrames(codec, VERDICT[t], key) for t in OpTarget}
        self.forged = {t: 0 for t in OpTarget}  # verdict frames about our nonce, bad MAC
        self.sent_at = 0.0  # wall clock (the frames' timestamps) of our last command
        self.received_at = 0.0  # timestamp of the last frame read

    def send(self, command: OpCommand, law: int = 0,
             target: OpTarget = OpTarget.CONTROLLER, nonce: int | None = None) -> None:
        data = make_command(self.op, self.counter, command, int(law), target, nonce, self.key)
        self.counter = (self.counter + 1) % self.op.counter_modulus
        self.sent_at = time.time()
        self.bus.send(can.Message(arbitration_id=self.op.frame_id, is_extended_id=False,
                                  data=data))

    def _recv(self, deadline: float) -> can.Message | None:
        """The next data frame before ``deadline`` that is not stale backlog."""
        while (left := deadline - time.monotonic()) > 0:
            msg = self.bus.recv(timeout=left)
            if msg is None or msg.is_error_frame or msg.is_remote_frame:
                continue
            if msg.timestamp and time.time() - msg.timestamp > BACKLOG_S:
                continue  # read late from our socket's backlog: no longer the node's word
            self.received_at = msg.timestamp or time.time()
            return msg
        return None

    def _poll(self, deadline: float) -> tuple[str, list[float]] | None:
        """The next accepted challenge/status frame before ``deadline``."""
        by_id = {rx.codec.frame_id: rx for rx in self.rx.values()}
        while (msg := self._recv(deadline)) is not None:
            rx = by_id.get(msg.arbitration_id)
            if rx is None or rx.accept(msg.data) != Status.OK:
                continue
            if rx.codec.name == "CONTROLLER_CHALLENGE":
                self.refusal = Refusal(int(rx.values[rx.codec.index("CtrlChallenge_LastRefusal")]))
            if rx.codec.name == "CONTROLLER_STATUS":
                v = rx.values
                self.state = State(int(v[rx.codec.index("CtrlStatus_State")]))
                self.law = law_name(int(v[rx.codec.index("CtrlStatus_Law")]))
            return rx.codec.name, rx.values
        return None

    def verdict(self, target: OpTarget, nonce: int, timeout: float,
                want: State | None = None) -> list[float] | None:
        """The decoded values of ``target``'s first verified *_VERDICT about ``nonce`` (the
        first in controller state ``want``, if given) before the timeout; the last verified
        one, or None, if none came in time.  Forged ones are counted in ``forged``."""
        vf = self.verdicts[target]
        out, got = [0.0] * len(vf.codec.signals), None
        deadline = time.monotonic() + timeout
        while (msg := self._recv(deadline)) is not None:
            if msg.arbitration_id == self.rx["CONTROLLER_STATUS"].codec.frame_id:
                self._status(msg.data)  # the law (unverified: not in the verdict)
            if msg.arbitration_id != vf.codec.frame_id:
                continue
            result = vf.check(msg.data, nonce, out)
            if result == "forged":
                self.forged[target] += 1
            elif result == "verified":
                got = list(out)
                if want is None or int(out[vf.index("State")]) == want:
                    break
        return got

    def _status(self, data: bytes | bytearray) -> None:
        rx = self.rx["CONTROLLER_STATUS"]
        if rx.accept(data) == Status.OK:
            self.law = law_name(int(rx.values[rx.codec.index("CtrlStatus_Law")]))

    def challenge(self, target: OpTarget, timeout: float) -> tuple[int, Refusal] | None:
        """(nonce, last refusal) of the next challenge frame of ``target``."""
        name, prefix = CHALLENGE[target]
        deadline = time.monotonic() + timeout
        while (got := self._poll(deadline)) is not None:
            if got[0] == name:
                c = self.codec[name]
                return (int(got[1][c.index(f"{prefix}_Nonce")]),
                        Refusal(int(got[1][c.index(f"{prefix}_LastRefusal")])))
        return None

    def fresh_challenge(self, target: OpTarget, timeout: float) -> tuple[int, Refusal] | None:
        """A nonce seen being drawn: answered at once, our command arrives long before it
        expires, so the next nonce is the node's verdict and not an expiry (a nonce seen
        for the first time may be about to expire: a verdict read off the expiry would say
        "accepted" for a command refused as STALE_NONCE)."""
        first = self.challenge(target, timeout)
        if first is None:
            return None
        deadline = time.monotonic() + NONCE_LIFETIME_S + timeout
        while (left := deadline - time.monotonic()) > 0:
            got = self.challenge(target, left)
            if got is not None and got[0] != first[0]:
                return got
        return first

    def challenges_after_send(self, n: int, timeout: float) -> None:
        """Read until ``n`` CONTROLLER_CHALLENGE frames received after our last command came
        (their refusal in ``refusal``), or the timeout."""
        deadline = time.monotonic() + timeout
        while n > 0 and (got := self._poll(deadline)) is not None:
            n -= got[0] == "CONTROLLER_CHALLENGE" and self.received_at > self.sent_at

    def status(self, timeout: float, want: State | None = None) -> State | None:
        """Wait for a CONTROLLER_STATUS (in state ``want`` if given); the last state seen."""
        deadline = time.monotonic() + timeout
        self.state, self.refusal = None, None
        while self._poll(deadline) is not None:
            if self.state is not None and (want is None or self.state == want):
                break
        return self.state


Say = Callable[[str, bool], None]  # one output line, and whether it goes to stderr


def print_line(line: str, error: bool = False) -> None:
    print(line, file=sys.stderr if error else sys.stdout)


EXPECTED = {OpCommand.ENABLE: State.ACTIVE, OpCommand.DISABLE: State.READY,
            OpCommand.ESTOP: State.ESTOP, OpCommand.RESET: State.READY}

COMMANDS = {c.name.lower().replace("_", "-"): c for c in OpCommand if c != OpCommand.NONE}


def _authenticated(link: OperatorLink, command: OpCommand, law: int, timeout: float,
                   say: Say = print_line) -> int:
    """Each target's verdict from its MAC'd *_VERDICT frame; exit 0 only when every one is
    a verified acceptance."""
    targets = [OpTarget.CONTROLLER, OpTarget.PLANT] if command == OpCommand.RESET \
        else [OpTarget.CONTROLLER]
    code, controller_nonce = 0, None
    for target in targets:
        who = target.name.lower()
        vf = link.verdicts[target]
        for attempt in range(1, STALE_TRIES + 1):
            first = link.fresh_challenge(target, timeout)
            if first is None:
                say(f"{command.name}: no {CHALLENGE[target][0]} within {timeout} s: the {who} "
                    "is not running or does not authenticate commands", True)
                return 1
            nonce = first[0]
            link.send(command, law, target, nonce)
            values = link.verdict(target, nonce, timeout)
            if values is None:
                _report_forged(link, command, say)
                say(f"{command.name}: no verified verdict from the {who} within {timeout} s"
                    + (" (only forged ones)" if link.forged[target] else ""), True)
                return 1
            refusal = Refusal(int(values[vf.index("LastRefusal")]))
            if refusal != Refusal.STALE_NONCE or attempt == STALE_TRIES:
                break
            # not carried out: the node drew a new nonce before our answer came (this tool
            # or the node was held up past the nonce's life); the next nonce is asked for
            say(f"{command.name} refused by the {who}: STALE_NONCE (its nonce changed before "
                "this answer arrived); answering its next nonce", True)
        assert values is not None  # (each attempt either has a verdict or returned)
        if refusal != Refusal.NONE:
            say(f"{command.name} refused by the {who}: {refusal.name}", False)
            code = 1
        else:
            say(f"{command.name} accepted by the {who}", False)
        if target == OpTarget.CONTROLLER:
            controller_nonce = nonce
        else:
            latched = [n for n in PLANT_LATCHES if values[vf.index(n)]]
            if latched:
                say(f"plant: latched {', '.join(latched)}"
                    + (" (released by a fresh ENABLE)" if latched == ["WatchdogLatched"]
                       else ""), False)
    if controller_nonce is not None:
        values = link.verdict(OpTarget.CONTROLLER, controller_nonce, timeout,
                              EXPECTED.get(command))
        if values is not None:
            state = State(int(values[link.verdicts[OpTarget.CONTROLLER].index("State")]))
            say(f"controller: {state.name}, law {link.law or '?'}", False)
    _report_forged(link, command, say)  # said; the exit code follows the verified verdict
    return code


def _report_forged(link: OperatorLink, command: OpCommand, say: Say = print_line) -> bool:
    """One line per node whose verdict was forged during this exchange."""
    for target, n in link.forged.items():
        if n:
            say(f"{command.name}: {n} FORGED {VERDICT[target]} frame(s) about this command "
                f"(MAC check failed): someone impersonates the {target.name.lower()}", False)
    return any(link.forged.values())


def execute(link: OperatorLink, command: OpCommand, law: int, timeout: float,
            repeat: int = 1, say: Say = print_line) -> int:
    """One command, as the tool carries it out (the console's panel calls this too): its
    lines go to ``say``; the exit code."""
    if link.key is not None and command in AUTHENTICATED_COMMANDS:
        return _authenticated(link, command, law, timeout, say)
    for _ in range(repeat):
        link.send(command, law)
    say(f"sent {command.name.lower().replace('_', '-')}"
        + (f" {law_name(law)}" if command == OpCommand.SELECT_LAW else ""), False)
    state = link.status(timeout, EXPECTED.get(command))
    if state is not None:
        say(f"controller: {state.name}, law {link.law or '?'}", False)
    return _unauthenticated_outcome(link, command, state, timeout, say)


def _unauthenticated_outcome(link: OperatorLink, command: OpCommand, state: State | None,
                             timeout: float, say: Say = print_line) -> int:
    """1, and one line saying why, when nobody confirmed the command, or the controller did
    not carry it out and its challenge frames name a refusal.  A keyed controller refuses
    every unauthenticated ENABLE/RESET/SELECT_LAW/START_TRAJECTORY (NOT_AUTHENTICATED), also
    when its state already is the one the command asks for (a RESET in READY)."""
    if state is None:
        say(f"{command.name}: no CONTROLLER_STATUS within {timeout:g} s: not confirmed (is "
            "a controller on this bus?)", True)
        return 1
    want = EXPECTED.get(command)
    if command in AUTHENTICATED_COMMANDS:
        # the status in the wanted state may have left before our frame was judged: of the
        # challenge frames received after it went out (every 10 ms), the second was
        # written after it was judged
        link.challenges_after_send(2, timeout)
    not_authenticated = command in AUTHENTICATED_COMMANDS and \
        link.refusal == Refusal.NOT_AUTHENTICATED
    if link.refusal in (None, Refusal.NONE) or (
            not not_authenticated and (want is None or state == want)):
        return 0
    assert link.refusal is not None
    hint = (f"; the controller checks a key: give --key-file FILE or ${KEY_ENV}"
            if not_authenticated else "")
    say(f"{command.name} refused by the controller: {link.refusal.name} (it stays "
        f"{state.name}){hint}", True)
    return 1
