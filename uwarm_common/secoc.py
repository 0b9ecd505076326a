"""Authenticated operator commands: challenge-response with a truncated AES-128-CMAC.

Each node that obeys OPERATOR_COMMAND publishes a fresh nonce in its *_CHALLENGE frame.  A
command that can move the arm or clear a latch (protocol.AUTHENTICATED_COMMANDS) carries
OpCmd_MAC = the first 4 bytes of AES-128-CMAC(key, nonce | data ID | command | law | target)
(SecOC's truncated MAC; the nonce is the freshness value).  The node accepts it only under its
current nonce, and then draws a new nonce (the node's job: ``NonceSource.rotate``), so the same
bytes never work twice; a nonce also expires after ``lifetime_ns`` (1 s), so a command
recorded more than ~1 s earlier is STALE_NONCE even if nothing was accepted meanwhile.
ESTOP, DISABLE and STOP_TRAJECTORY need no MAC: stopping never needs a key.

Bounded work per frame: every CMAC a node computes for an operator frame is paid from a
``MacBudget`` (MAC_CHECKS_PER_MS, refilled with time), so a flood of frames with random MACs
costs each cycle at most a known time; a frame whose checks the budget cannot pay is refused
unchecked and counted (``OperatorGate.over_budget``, MAC_BUDGET in the nodes' summaries).
Stop commands need no MAC and so never touch the budget.

Pure: frame builders and a verifier; the nodes own the clock and the bus.
"""

from __future__ import annotations

import os
import stat
import sys
from collections import deque
from collections.abc import Collection
from dataclasses import dataclass
from pathlib import Path

from cryptography.hazmat.primitives.ciphers import algorithms
from cryptography.hazmat.primitives.cmac import CMAC

from uwarm_common.codec import MessageCodec, Receiver, Status
from uwarm_common.config import ConfigError
from uwarm_common.protocol import (
    AUTHENTICATED_COMMANDS,
    OPERATOR_RESYNC_NS,
    OpCommand,
    OpTarget,
    Refusal,
)

MAC_BYTES = 4
KEY_ENV = "UWARM_KEY_FILE"

# The MAC budget's arithmetic.  One check (CommandVerifier._mac: a prepared CMAC context
# copied, the 9-byte input, the tag) measured 1.8-1.9 us on this shared 2-core VM under load
# (tests/unit/test_mac_budget.py; a fresh CMAC with its key schedule, as before: 3.9-4.9 us).
# A forged frame costs at most 1 + 1 + 8 checks (the current nonce, one just expired within
# its grace, the 8 remembered ones that name a replay STALE_NONCE): 25-42 us with its decode.
# Allowed: 24 checks per millisecond, 24 x 1.9 = 46 us, and <= 24 x 4 = 96 us (under 10 % of
# the 1 kHz period) should load double the cost: about 2 forged frames per ms are checked,
# the rest refused (MAC_BUDGET) at the cost of a decode; a genuine command needs 1 check.
MAC_CHECKS_PER_MS = 24


class KeyFileError(ConfigError):
    """A key file that cannot be used: a ConfigError, so the nodes' config_guard prints its
    one line and exits 2."""


def load_key(path: str | Path) -> bytes:
    """16 raw bytes or 32 hex digits, in a file only its owner may read."""
    p = Path(path)
    try:
        mode = p.stat().st_mode
    except OSError as exc:
        raise KeyFileError(f"key file {p}: {exc.strerror}") from None
    if not stat.S_ISREG(mode):
        raise KeyFileError(f"key file {p}: not a regular file")
    if mode & 0o077:
        raise KeyFileError(f"key file {p} is accessible by group/others (mode "
                        f"{stat.S_IMODE(mode):04o}); run: chmod 600 {p}")
    raw = p.read_bytes()
    if len(raw) == 16:
        return raw
    text = raw.decode("ascii", "replace").strip()
    try:
        key = bytes.fromhex(text)
    except ValueError:
        key = b""
    if len(key) != 16:
        raise KeyFileError(f"key file {p}: expected an AES-128 key (16 bytes, or 32 hex digits)")
    return key


def operator_key(configured: str, role: str = "controller") -> bytes | None:
    """The key a node checks operator commands with: its config's ``key_file``, else
    $UWARM_KEY_FILE; None (and one line saying so) when there is neither."""
    path = configured or os.environ.get(KEY_ENV, "")
    if not path:
        print(f"{role}: operator commands are unauthenticated (no key_file, no ${KEY_ENV}): "
              "anyone on the bus can ENABLE and RESET", file=sys.stderr)
        return None
    return load_key(path)


def cmac(key: bytes, message: bytes) -> bytes:
    """Full 16-byte AES-CMAC (RFC 4493)."""
    c = CMAC(algorithms.AES(key))
    c.update(message)
    return c.finalize()


def mac_input(nonce: int, data_id: int, command: int, law: int, target: int) -> bytes:
    return (nonce & 0xFFFFFFFF).to_bytes(4, "little") + data_id.to_bytes(2, "little") \
        + bytes((command & 0xFF, law & 0xFF, target & 0xFF))


def truncated_mac(key: bytes, nonce: int, data_id: int, command: int, law: int,
                  target: int) -> int:
    """OpCmd_MAC's raw value: the CMAC's first 4 bytes land in frame bytes 4..7 in order."""
    tag = cmac(key, mac_input(nonce, data_id, command, law, target))
    return int.from_bytes(tag[:MAC_BYTES], "little")


class MacBudget:
    """At most ``per_ms`` CMAC checks per millisecond of the node's clock: a credit in
    nanoseconds that refills with time, capped at one millisecond's worth, so no burst can
    spend more than that in one cycle.  ``take`` asks for a frame's worst case up front
    (all or nothing: a frame is checked completely or not at all), ``refund`` returns the
    checks a frame did not need."""

    def __init__(self, now_ns: int, per_ms: int = MAC_CHECKS_PER_MS) -> None:
        if per_ms < 1:
            raise ValueError("the MAC budget needs at least one check per millisecond")
        self.check_ns = 1_000_000 // per_ms  # credit one check uses
        self.cap_ns = self.check_ns * per_ms
        self.credit_ns = self.cap_ns
        self._at = now_ns
        self.refused = 0  # frames refused unchecked

    def take(self, checks: int, now_ns: int) -> bool:
        credit = min(self.cap_ns, self.credit_ns + max(0, now_ns - self._at))
        self._at = now_ns
        need = checks * self.check_ns
        if need > credit:
            self.credit_ns = credit
            self.refused += 1
            return False
        self.credit_ns = credit - need
        return True

    def refund(self, checks: int) -> None:
        self.credit_ns = min(self.cap_ns, self.credit_ns + checks * self.check_ns)


def new_nonce() -> int:
    return int.from_bytes(os.urandom(4), "little")


def make_command(codec: MessageCodec, counter: int, command: OpCommand, law: int = 0,
                 target: OpTarget = OpTarget.CONTROLLER, nonce: int | None = None,
                 key: bytes | None = None) -> bytes:
    """One OPERATOR_COMMAND frame; MAC'd when ``key`` and ``nonce`` are given and the command
    needs it, 0 otherwise."""
    values = [0.0] * len(codec.signals)
    mac = 0
    if key is not None and nonce is not None and command in AUTHENTICATED_COMMANDS:
        mac = truncated_mac(key, nonce, codec.data_id, int(command), law, int(target))
    for name, value in (("OpCmd_Counter", counter % codec.counter_modulus),
                        ("OpCmd_Command", int(command)), ("OpCmd_Law", law),
                        ("OpCmd_Target", int(target)), ("OpCmd_MAC", mac)):
        values[codec.index(name)] = float(value)
    frame = bytearray(codec.length)
    codec.encode(values, frame)
    return bytes(frame)


class NonceSource:
    """A node's challenge: current nonce, a few previous ones (to tell a replay, STALE_NONCE,
    from a forgery, BAD_MAC), a new one on ``rotate`` (after every authenticated command) and
    after ``lifetime_ns``.  An expiry must not race an operator already answering: for
    ``grace_ns`` after one, the expired nonce is still ``valid`` (never after a ``rotate``)."""

    def __init__(self, now_ns: int, lifetime_ns: int = 1_000_000_000, remember: int = 8,
                 grace_ns: int = 50_000_000) -> None:
        self.lifetime_ns, self.grace_ns = lifetime_ns, grace_ns
        self.previous: deque[int] = deque(maxlen=remember)
        # the low byte no new nonce may have: the *_VERDICT frames' hint (the low byte of the
        # nonce the last judged command answered; 0 before any).  A new nonce sharing it made
        # the verdicts still about the old nonce look like ours with a bad MAC to a tool
        # answering the new one: a false FORGED (seen once in a CiA 402 test, 1 in 256)
        self.avoid_hint = 0
        self.current = self._draw()
        self._since = now_ns
        self._expired: int | None = None  # the nonce an expiry replaced, within its grace

    def _draw(self) -> int:
        n = new_nonce()
        while n & 0xFF == self.avoid_hint or n in self.previous:
            n = new_nonce()
        return n

    def tick(self, now_ns: int) -> int:
        if now_ns - self._since >= self.lifetime_ns:
            expired = self.current
            self.rotate(now_ns)
            self._expired = expired
        return self.current

    def rotate(self, now_ns: int) -> int:
        self.previous.append(self.current)
        self.current = self._draw()
        self._since = now_ns
        self._expired = None
        return self.current

    def valid(self, now_ns: int) -> tuple[int, ...]:
        """The nonces a command may answer now: the current one, and one just expired."""
        if self._expired is not None and now_ns - self._since < self.grace_ns:
            return (self.current, self._expired)
        return (self.current,)


@dataclass(frozen=True)
class Verdict:
    accepted: bool  # act on the command
    refusal: Refusal  # NONE when accepted (or ignored)
    command: OpCommand
    law: int
    for_us: bool = True  # False: an authenticated command for the other node (ignore it)
    status: Status = Status.OK  # the E2E layer's verdict on the frame
    over_budget: bool = False  # refused unchecked: the MAC budget could not pay its checks
    nonce: int = 0  # the nonce its MAC answered (a stale one: that old one; else the current)


class CommandVerifier:
    """What a node does with one OPERATOR_COMMAND frame.  ``key=None``: unauthenticated mode,
    today's behaviour (every E2E-valid command accepted).  ``budget``: every CMAC is paid
    from it (None: unbounded, for tools and tests)."""

    def __init__(self, codec: MessageCodec, key: bytes | None, target: OpTarget,
                 budget: MacBudget | None = None) -> None:
        self.codec, self.key, self.target = codec, key, target
        self.budget = budget
        self.i_cmd, self.i_law, self.i_target, self.i_mac = codec.indices(
            "OpCmd_Command", "OpCmd_Law", "OpCmd_Target", "OpCmd_MAC")
        self._values = [0.0] * len(codec.signals)
        # the key schedule once: each check copies this context (5x cheaper than a new one)
        self._cmac = CMAC(algorithms.AES(key)) if key is not None else None

    def _mac(self, nonce: int, command: int, law: int, target: int) -> int:
        assert self._cmac is not None
        c = self._cmac.copy()
        c.update(mac_input(nonce, self.codec.data_id, command, law, target))
        return int.from_bytes(c.finalize()[:MAC_BYTES], "little")

    def verify(self, frame: bytes | bytearray, nonce: int | tuple[int, ...],
               previous: Collection[int] = (), now_ns: int = 0) -> Verdict:
        """``nonce``: the current nonce (or ``NonceSource.valid(now)``); ``previous``: older
        ones, only to name a replay STALE_NONCE instead of BAD_MAC; ``now_ns``: for the
        budget."""
        status = Status(self.codec.decode(frame, self._values))
        v = self._values
        if status != Status.OK:
            return Verdict(False, Refusal.NONE, OpCommand.NONE, 0, status=status)
        try:
            command = OpCommand(int(v[self.i_cmd]))
        except ValueError:
            return Verdict(False, Refusal.NONE, OpCommand.NONE, 0, status=Status.OUT_OF_RANGE)
        law, target, mac = int(v[self.i_law]), int(v[self.i_target]), int(v[self.i_mac])
        if self.key is None or command not in AUTHENTICATED_COMMANDS:
            return Verdict(True, Refusal.NONE, command, law)
        if target != self.target:
            return Verdict(False, Refusal.NONE, command, law, for_us=False)
        currents = (nonce,) if isinstance(nonce, int) else nonce
        if mac == 0:
            return Verdict(False, Refusal.NOT_AUTHENTICATED, command, law, nonce=currents[0])
        worst = len(currents) + len(previous)
        budget = self.budget
        if budget is not None and not budget.take(worst, now_ns):
            return Verdict(False, Refusal.NONE, command, law, over_budget=True)
        checks = 0
        # the current nonces first (accepted), then the expired ones (refused, STALE_NONCE)
        for nonces, accepted, why in ((currents, True, Refusal.NONE),
                                      (previous, False, Refusal.STALE_NONCE)):
            for nonce in nonces:
                checks += 1
                if mac == self._mac(nonce, int(command), law, target):
                    if budget is not None:
                        budget.refund(worst - checks)
                    return Verdict(accepted, why, command, law, nonce=nonce)
        return Verdict(False, Refusal.BAD_MAC, command, law, nonce=currents[0])


class OperatorGate:
    """A node's door for OPERATOR_COMMAND: the E2E check (CRC, the event stream's counter),
    then the MAC against this node's current nonce, which is rotated after every
    authenticated command (accepted or refused on its MAC; not one that carries no MAC), its
    checks paid from the node's MAC budget.
    None: the frame failed the E2E check (counted in ``rx.rejected``) or the budget could
    not pay its checks (counted in ``over_budget``; the nonce stays: nothing was judged)."""

    def __init__(self, codec: MessageCodec, key: bytes | None, target: OpTarget,
                 now_ns: int, mac_checks_per_ms: int = MAC_CHECKS_PER_MS) -> None:
        self.rx = Receiver(codec, None, OPERATOR_RESYNC_NS)
        self.budget = MacBudget(now_ns, mac_checks_per_ms)
        self.verifier = CommandVerifier(codec, key, target, self.budget)
        self.authenticated = key is not None
        self.nonces = NonceSource(now_ns)
        # the nonce the last judged command answered: what the *_VERDICT frames are MAC'd to,
        # so its sender finds the verdict about its own command, also when it answered a
        # nonce just expired (the grace) or an old one (STALE_NONCE)
        self.answered = 0

    @property
    def over_budget(self) -> int:
        return self.budget.refused

    def judge(self, data: bytes | bytearray, now_ns: int) -> Verdict | None:
        if self.rx.accept(data, now_ns) != Status.OK:
            return None
        nonces = self.nonces
        verdict = self.verifier.verify(data, nonces.valid(now_ns), nonces.previous, now_ns)
        if verdict.over_budget:
            self.rx.accepted -= 1  # it passed E2E but is refused: counted once, here
            return None
        if verdict.for_us and self.authenticated and verdict.command in AUTHENTICATED_COMMANDS \
                and verdict.refusal != Refusal.NOT_AUTHENTICATED:
            # judged: this nonce never works again.  A frame with no MAC at all is no guess
            # at it and costs no check: rotating on one let any unauthenticated sender (a
            # tool run without the key) make a genuine operator's answer STALE_NONCE
            self.answered = verdict.nonce
            nonces.avoid_hint = verdict.nonce & 0xFF  # before the next nonce is drawn
            nonces.rotate(now_ns)
        return verdict


class OperatorInbox(OperatorGate):
    """The gate of a node that acts on a command at once (the plant: no supervisor stands
    between the bus and its drives), with its refusals counted and the last one kept for the
    node's *_CHALLENGE frame (NONE again once a command is accepted)."""

    def __init__(self, codec: MessageCodec, key: bytes | None, target: OpTarget,
                 now_ns: int) -> None:
        super().__init__(codec, key, target, now_ns)
        self.last_refusal = Refusal.NONE
        self.refusals = 0

    def judge(self, data: bytes | bytearray, now_ns: int) -> Verdict | None:
        """Act on the verdict only when ``accepted``: otherwise it was refused, or it is an
        authenticated command for the other node."""
        verdict = super().judge(data, now_ns)
        if verdict is not None and verdict.for_us:
            if verdict.accepted:
                self.last_refusal = Refusal.NONE
            else:
                self.last_refusal = verdict.refusal
                self.refusals += 1
        return verdict
