"""Secured CAN FD profile of the cyclic frames (dbc/uwarm_fd_secoc.dbc), SecOC style.

Bytes 0..7 are the classic frame (E2E CRC, alive counter, signals), then ``*_Freshness`` (the
low 32 bits of the freshness value) and ``*_MAC`` = the first 4 bytes of AES-128-CMAC(key,
data ID (2 bytes LE) | freshness high part (4 bytes LE) | bytes 1..11).  The receiver checks
the E2E layer, then that the freshness is newer than the last accepted one (REPLAYED
otherwise, STALE if equal; serial-number order, RFC 1982, for the counter), then the MAC
(BAD_MAC), then the alive counter for lost frames (COUNTER_JUMP above ``max_delta``).  A
recorded frame never verifies again, and a node without the key cannot make one (2^-32 per
try).

Two freshness sources:
* ``clock_us`` given (both ends): the freshness value is the sender's clock in microseconds;
  the frame carries its low 32 bits, the MAC covers the rest (SecOC's truncated freshness:
  the receiver rebuilds the full value as the one nearest its own clock), and the receiver
  refuses a frame more than ``window_us`` (1 s) from its own clock - so a frame recorded more
  than ~1 s earlier is refused even by a receiver that has just started, also one recorded a
  whole number of 2^32 us (71.6 min) earlier.  Needs clocks agreeing within the window (one
  host: CLOCK_REALTIME; separate ECUs: PTP/NTP).  What the nodes use (``node_clock_us``).
* otherwise a counter (+1 per frame, random start, high part 0): no clock needed, but a
  receiver that starts while an attacker replays trusts the first authentic frame it sees.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable

from cryptography.hazmat.primitives.ciphers import algorithms
from cryptography.hazmat.primitives.cmac import CMAC

from uwarm_common.codec import Codec, DbcError, MessageCodec, Receiver, Status, Transmitter
from uwarm_common.data_files import data_path
from uwarm_common.protocol import bound_receiver, bound_transmitter, epoch_bits
from uwarm_common.secoc import MAC_BYTES, KeyFileError, load_key

_OK = Status.OK  # a module name: an enum member's lookup costs ~1 us here, per frame

FV_MOD = 1 << 32
HALF = 1 << 31


MIN_MAC_BITS = 24  # SecOC profile 1's truncated MAC; shorter is guessable within a run


class SecuredLayout:
    """Where a secured frame keeps its freshness and MAC, read from the DBC.

    CAN FD profile: ``*_Freshness`` (32 bits, the low half of the freshness value) and then
    ``*_MAC`` (32 bits) as the frame's last 8 bytes.  Classic profile (no ``*_Freshness``):
    the alive counter is the truncated freshness value and ``*_MAC`` (>= 24 bits, whole
    bytes) ends the frame.  The MAC covers everything between the CRC byte and itself."""

    def __init__(self, codec: MessageCodec) -> None:
        prefix = codec.signal_names[codec.counter_index].rsplit("_", 1)[0]  # "TorqueCmd"
        self.i_mac = codec.index(f"{prefix}_MAC")
        mac = codec.signals[self.i_mac]
        if mac.signed or mac.length % 8 or mac.length < MIN_MAC_BITS or mac.start % 8 \
                or mac.start + mac.length != 8 * codec.length or mac.length > 8 * MAC_BYTES:
            raise DbcError(f"{codec.name}: {prefix}_MAC must be unsigned, {MIN_MAC_BITS} to "
                           f"{8 * MAC_BYTES} bits in whole bytes, and end the frame")
        self.mac_at, self.mac_bytes = mac.start // 8, mac.length // 8
        self.classic = f"{prefix}_Freshness" not in codec.signal_names
        if self.classic:
            self.i_fv, self.fv_bits = codec.counter_index, codec.counter_width
            return
        self.i_fv = codec.index(f"{prefix}_Freshness")
        fv = codec.signals[self.i_fv]
        self.fv_bits = fv.length
        if (fv.length, mac.length, fv.signed) != (32, 32, False) or fv.start + 32 != mac.start:
            raise DbcError(f"{codec.name}: the secured CAN FD profile needs {prefix}_Freshness "
                           f"(32 bits) and then {prefix}_MAC (32 bits) as the frame's last "
                           "8 bytes")


def _secured_layout(codec: MessageCodec) -> tuple[int, int, int]:
    layout = SecuredLayout(codec)
    if layout.classic:
        raise DbcError(f"{codec.name}: the secured CAN FD profile needs a *_Freshness signal")
    return layout.i_fv, layout.i_mac, layout.mac_at


SECURED_MESSAGES = ("TORQUE_COMMAND", "ENCODER_FEEDBACK")
# secured classic: a message without room for a MAC is authenticated by a frame of its own
AUTHENTICATORS = {"ENCODER_FEEDBACK": "ENCODER_AUTH"}


def authenticator_of(codec: Codec, name: str) -> MessageCodec | None:
    """The DBC's authenticator frame of message ``name`` (secured classic), if it has one."""
    auth = AUTHENTICATORS.get(name)
    return codec.messages.get(auth) if auth is not None else None


def check_authenticator(codec: MessageCodec, auth: MessageCodec) -> SecuredLayout:
    """The authenticator frame's layout: a classic frame whose alive counter is the
    authenticated frame's truncated freshness (same width, so the two pair by it) and which
    ends in a MAC of at least 24 bits; sent every period the authenticated frame is."""
    if auth.is_fd:
        raise DbcError(f"{auth.name}: the secured classic profile's authenticator is a CAN FD "
                       "frame")
    if is_mac_stream(codec):
        raise DbcError(f"{codec.name} carries a MAC itself and has an authenticator frame "
                       f"({auth.name}): give one")
    layout = SecuredLayout(auth)
    if not layout.classic:
        raise DbcError(f"{auth.name}: an authenticator carries the authenticated frame's "
                       "truncated freshness as its alive counter (no *_Freshness signal)")
    if auth.counter_width != codec.counter_width:
        raise DbcError(f"{auth.name}: its alive counter ({auth.counter_width} bits) must be as "
                       f"wide as {codec.name}'s ({codec.counter_width}): they pair by it")
    if auth.cycle_time_ms != codec.cycle_time_ms:
        raise DbcError(f"{auth.name}: GenMsgCycleTime {auth.cycle_time_ms} ms, but it "
                       f"authenticates {codec.name} every {codec.cycle_time_ms} ms")
    if auth.frame_id <= codec.frame_id:
        raise DbcError(f"{auth.name}: ID {auth.frame_id:#x} would win arbitration over "
                       f"{codec.name} ({codec.frame_id:#x}), the frame it follows")
    return layout
FD_DBC_PATH = data_path("uwarm_fd_secoc.dbc")  # package data; in the repo a symlink
CLASSIC_DBC_PATH = data_path("uwarm_classic_secoc.dbc")
FRAME_KEY_ENV = "UWARM_FD_KEY_FILE"


def classic_layout(codec: MessageCodec, authenticator: MessageCodec | None) -> SecuredLayout:
    """Where a secured classic frame's freshness and MAC are: in the frame itself, or (with
    ``authenticator``) in its authenticator frame."""
    if authenticator is not None:
        return check_authenticator(codec, authenticator)
    layout = SecuredLayout(codec)
    if not layout.classic:
        raise DbcError(f"{codec.name}: not a secured classic frame")
    return layout


def check_secured_profile(codec: Codec) -> None:
    """The secured DBC's 1 kHz messages are CAN FD frames with freshness + MAC at the end."""
    for name in SECURED_MESSAGES:
        m = codec[name]
        if not m.is_fd:
            raise DbcError(f"{codec.path}: {name} is not a CAN FD frame (VFrameFormat)")
        _secured_layout(m)


def check_secured_classic_profile(codec: Codec) -> None:
    """The secured classic DBC: TORQUE_COMMAND is a classic frame whose alive counter is the
    truncated freshness, ending in a MAC of at least 24 bits (SecOC profile 1), and bound to
    the epoch CtrlChallenge_TorqueEpoch publishes (the freshness bits above the counter);
    ENCODER_FEEDBACK is authenticated by its authenticator frame (``check_authenticator``)."""
    m = codec["TORQUE_COMMAND"]
    if m.is_fd:
        raise DbcError(f"{codec.path}: the secured classic profile's TORQUE_COMMAND is a CAN FD "
                       "frame")
    if not SecuredLayout(m).classic:
        raise DbcError(f"{codec.path}: TORQUE_COMMAND: the secured classic profile's truncated "
                       "freshness is the alive counter (no *_Freshness signal)")
    if epoch_bits(codec, "TORQUE_COMMAND") < 16:
        raise DbcError(f"{codec.path}: CtrlChallenge_TorqueEpoch: the secured classic profile "
                       "needs at least 16 epoch bits (the freshness bits a receiver syncs on)")
    for name in SECURED_MESSAGES:
        if codec[name].is_fd:
            raise DbcError(f"{codec.path}: {name} is a CAN FD frame in the classic profile")
    feedback = codec["ENCODER_FEEDBACK"]
    auth = authenticator_of(codec, "ENCODER_FEEDBACK")
    if auth is None and not is_mac_stream(feedback):
        raise DbcError(f"{codec.path}: ENCODER_FEEDBACK is not authenticated: the secured "
                       f"classic profile needs its authenticator frame "
                       f"{AUTHENTICATORS['ENCODER_FEEDBACK']}")
    if auth is not None:
        try:
            check_authenticator(feedback, auth)
        except DbcError as exc:
            raise DbcError(f"{codec.path}: {exc}") from None


def node_clock_us() -> int:
    """The nodes' freshness clock: CLOCK_REALTIME in microseconds (the same in every process
    of one host; separate ECUs need synchronised clocks)."""
    return time.time_ns() // 1000


def node_clock_ms() -> int:
    """The secured classic profile's clock: the same, in milliseconds (one frame slot)."""
    return time.time_ns() // 1_000_000


def is_secured(codec: Codec) -> bool:
    """The DBC's cyclic frames are CAN FD frames: the secured profile."""
    return any(codec[name].is_fd for name in SECURED_MESSAGES)


def is_secured_classic(codec: Codec) -> bool:
    """The DBC's TORQUE_COMMAND is a classic frame with a MAC: the secured classic profile."""
    m = codec["TORQUE_COMMAND"]
    return not m.is_fd and "TorqueCmd_MAC" in m.signal_names


def is_mac_stream(m: MessageCodec) -> bool:
    """This cyclic message carries a MAC in its DBC (a secured stream when keyed)."""
    prefix = m.signal_names[m.counter_index].rsplit("_", 1)[0]
    return f"{prefix}_MAC" in m.signal_names


# the two secured profiles, as check_profile_choice names them: the flag, the profile, what a
# DBC of the other kind has instead, its DBC, the key flag it is named with
_PROFILE_WORDS = (
    ("--fd", "secured CAN FD", "is a classic frame", "dbc/uwarm_fd_secoc.dbc", "--fd-key-file"),
    ("--secured-classic", "secured classic", "carries no MAC", "dbc/uwarm_classic_secoc.dbc",
     "--frame-key-file"),
)


def check_profile_choice(codec: Codec, fd: bool, classic: bool | None = None) -> None:
    """The profile flags and the DBC agree.  ``fd``: --fd (the nodes: a key is given);
    ``classic``: --secured-classic; None: whichever secured profile the DBC is (the nodes'
    check, the flags were checked by the CLI)."""
    secured, secured_classic = is_secured(codec), is_secured_classic(codec)
    if classic is None:
        if fd and not (secured or secured_classic):
            raise DbcError(f"{codec.path}: a frame key is given, but this DBC's TORQUE_COMMAND "
                           "carries no MAC (use dbc/uwarm_fd_secoc.dbc or "
                           "dbc/uwarm_classic_secoc.dbc)")
        if not fd and (secured or secured_classic):
            raise DbcError(f"{codec.path}: this DBC is a secured profile, but no frame key is "
                           "given")
        fd, classic = fd and secured, fd and secured_classic
    if fd and classic:
        raise DbcError("--fd and --secured-classic are two profiles: give one")
    for (flag, name, other, dbc, key_flag), asked, is_it in zip(
            _PROFILE_WORDS, (fd, classic), (secured, secured_classic), strict=True):
        if asked and not is_it:
            raise DbcError(f"{codec.path}: {flag} runs the {name} profile, but this DBC's "
                           f"TORQUE_COMMAND {other} (use {dbc}, or leave --dbc out)")
        if is_it and not asked:
            raise DbcError(f"{codec.path}: this DBC is the {name} profile: give {flag} (and a "
                           f"key: {key_flag})")
    if secured:
        check_secured_profile(codec)
    if secured_classic:
        check_secured_classic_profile(codec)


def frame_key(configured: str | None, profile: str = "--fd") -> bytes:
    """The secured profile's key: ``--frame-key-file`` (alias ``--fd-key-file``), else
    $UWARM_FD_KEY_FILE; there is no secured profile without one."""
    path = configured or os.environ.get(FRAME_KEY_ENV, "")
    if not path:
        what = "secured CAN FD" if profile == "--fd" else "secured classic"
        raise KeyFileError(f"{profile}: the {what} profile needs a key: --fd-key-file FILE "
                           f"or ${FRAME_KEY_ENV} (16 bytes or 32 hex digits, mode 600)")
    return load_key(path)


def cyclic_receiver(codec: Codec, name: str, max_delta: int, key: bytes | None,
                    sync_gap_ns: int | None = None
                    ) -> Receiver | SecuredReceiver | ClassicSecuredReceiver:
    """A node's receiver of the peer's 1 kHz stream: freshness-bound classic (no key, or a
    message neither MAC'd nor with an authenticator frame), secured CAN FD with the nodes'
    clock freshness, or secured classic (truncated freshness, synced on the epoch; the MAC
    in the frame or in its authenticator frame)."""
    m = codec[name]
    auth = authenticator_of(codec, name) if not m.is_fd else None
    if key is None or not (is_mac_stream(m) or auth is not None):
        return bound_receiver(codec, name, max_delta, sync_gap_ns=sync_gap_ns)
    if not m.is_fd:
        return ClassicSecuredReceiver(m, key, epoch_bits(codec, name), max_delta,
                                      clock_ms=node_clock_ms, sync_gap_ns=sync_gap_ns,
                                      authenticator=auth)
    return SecuredReceiver(m, key, max_delta, clock_us=node_clock_us)


def cyclic_transmitter(codec: Codec, name: str, key: bytes | None
                       ) -> Transmitter | SecuredTransmitter | ClassicSecuredTransmitter:
    """The matching sender of a node's own 1 kHz stream (``key``: secured where the DBC gives
    the message a MAC)."""
    m = codec[name]
    auth = authenticator_of(codec, name) if not m.is_fd else None
    if key is None or not (is_mac_stream(m) or auth is not None):
        return bound_transmitter(codec, name)
    if not m.is_fd:
        return ClassicSecuredTransmitter(m, key, epoch_bits(codec, name), clock_ms=node_clock_ms,
                                         authenticator=auth)
    return SecuredTransmitter(m, key, clock_us=node_clock_us)


class _Mac:
    """AES-128-CMAC(key, data ID (2 bytes LE) | the freshness bits not on the wire
    (``high_bytes``, LE) | the frame's authenticated bytes), truncated to ``mac_bytes``."""

    def __init__(self, key: bytes, data_id: int, high_bytes: int = 4,
                 mac_bytes: int = MAC_BYTES) -> None:
        self._base = CMAC(algorithms.AES(key))
        self._base.update(data_id.to_bytes(2, "little"))
        self._high_mask = (1 << (8 * high_bytes)) - 1
        self.high_bytes, self.mac_bytes = high_bytes, mac_bytes

    def tag(self, high: int, authenticated: bytes | bytearray | memoryview,
            more: bytes | bytearray | memoryview = b"") -> bytes:
        """``more``: bytes after ``authenticated`` (an authenticator frame's own bytes)."""
        c = self._base.copy()
        c.update((high & self._high_mask).to_bytes(self.high_bytes, "little")
                 + bytes(authenticated) + bytes(more))
        return c.finalize()[:self.mac_bytes]


class SecuredTransmitter:
    def __init__(self, codec: MessageCodec, key: bytes, freshness: int | None = None,
                 clock_us: Callable[[], int] | None = None) -> None:
        self.codec = codec
        self.i_fv, self.i_mac, self.mac_at = _secured_layout(codec)
        self.values: list[float] = [0.0] * len(codec.signals)
        self.buffer = bytearray(codec.length)
        self.counter = 0
        self.clock_us = clock_us
        start = int.from_bytes(os.urandom(4), "little") if freshness is None else freshness
        self.freshness = start % FV_MOD  # the next frame's (counter mode)
        self._last = -1
        self._mac = _Mac(key, codec.data_id)

    epoch = 0  # no epoch to publish: the freshness value is in the frame

    def pack(self) -> bytearray:
        codec, v = self.codec, self.values
        if self.clock_us is not None:
            full = self.clock_us()
            if full <= self._last:
                full = self._last + 1  # two frames in one microsecond: still newer
        else:
            full = self.freshness
            self.freshness = (full + 1) % FV_MOD
        self._last = full
        v[codec.counter_index] = self.counter
        v[self.i_fv] = full % FV_MOD
        v[self.i_mac] = 0
        codec.encode(v, self.buffer)  # lays the frame out; encoded again with the MAC below
        tag = self._mac.tag(full >> 32, memoryview(self.buffer)[1:self.mac_at])
        v[self.i_mac] = int.from_bytes(tag, "little")
        codec.encode(v, self.buffer)
        self.counter = (self.counter + 1) % codec.counter_modulus
        return self.buffer


class SecuredReceiver:
    def __init__(self, codec: MessageCodec, key: bytes, max_delta: int = 3,
                 clock_us: Callable[[], int] | None = None,
                 window_us: int = 1_000_000) -> None:
        self.codec = codec
        self.i_fv, self.i_mac, self.mac_at = _secured_layout(codec)
        self.max_delta = max_delta
        self.clock_us, self.window_us = clock_us, window_us
        self.values: list[float] = [0.0] * len(codec.signals)
        self._scratch: list[float] = [0.0] * len(codec.signals)
        self.freshness = -1  # last accepted (full value in clock mode)
        self.last_counter = -1
        self.accepted = 0
        self.lost = 0
        self.rejected = [0] * len(Status)
        self._mac = _Mac(key, codec.data_id)

    needs_sync = False  # the freshness value is in the frame: nothing to synchronise on

    def synchronise(self, epoch: int) -> None:
        """Nothing to do (the classic bound receiver's interface)."""

    def accept(self, data: bytes | bytearray, now_ns: int = 0) -> Status:
        status = self._judge(data)
        if status == _OK:
            self._scratch, self.values = self.values, self._scratch
            self.accepted += 1
            return _OK
        self.rejected[status] += 1
        return status

    def _judge(self, data: bytes | bytearray) -> Status:
        scratch = self._scratch
        status = self.codec.decode(data, scratch)
        if status != _OK:
            return Status(status)
        fv = int(scratch[self.i_fv])
        if self.clock_us is not None:
            now = self.clock_us()
            fv = now + ((fv - now + HALF) % FV_MOD - HALF)  # the full value nearest our clock
            if abs(fv - now) > self.window_us:
                return Status.REPLAYED  # recorded (or sent) outside the freshness window
            if self.freshness >= 0 and fv <= self.freshness:
                return Status.STALE if fv == self.freshness else Status.REPLAYED
        elif self.freshness >= 0:
            step = (fv - self.freshness) % FV_MOD
            if step == 0:
                return Status.STALE
            if step >= HALF:
                return Status.REPLAYED
        if self._mac.tag(fv >> 32, memoryview(data)[1:self.mac_at]) != \
                bytes(data[self.mac_at:self.mac_at + MAC_BYTES]):
            return Status.BAD_MAC
        self.freshness = fv  # authentic and newer: it advances even when the counter jumped
        counter = int(scratch[self.codec.counter_index])
        previous, self.last_counter = self.last_counter, counter
        if previous >= 0:
            delta = (counter - previous) % self.codec.counter_modulus
            if delta == 0 or delta > self.max_delta:
                return Status.COUNTER_JUMP
            self.lost += delta - 1
        return _OK


CLASSIC_HIGH_BYTES = 8  # the 64-bit freshness value above the counter: never wraps in a run


def _nearest(reference: int, low: int, bits: int) -> int:
    """The value nearest ``reference`` whose low ``bits`` are ``low``."""
    half = 1 << (bits - 1)
    return reference + ((low - reference + half) % (1 << bits) - half)


class ClassicSecuredTransmitter(Transmitter):
    """The secured classic profile's sender: a freshness-bound stream (the alive counter is
    the low bits of the freshness value, the epoch above it published in the challenge frame
    and bound into the CRC) whose frames also end in a truncated CMAC over the whole 64-bit
    freshness value.  The value starts at the sender's clock in milliseconds (``clock_ms``)
    and counts frames, so it never wraps and a new session's values lie above an old one's
    (for a real-time sender, which sends at most one frame per ms).

    ``authenticator`` (a frame without room for a MAC, ENCODER_FEEDBACK): the MAC goes into
    that frame instead, built by each ``pack`` into ``auth_buffer``, to be sent right after
    the frame; it carries the frame's truncated freshness and a MAC over the frame's bytes
    1.. and its own bytes before the MAC."""

    def __init__(self, codec: MessageCodec, key: bytes, epoch_bits: int,
                 freshness: int | None = None, clock_ms: Callable[[], int] | None = None,
                 authenticator: MessageCodec | None = None) -> None:
        layout = classic_layout(codec, authenticator)
        if freshness is None:
            freshness = clock_ms() if clock_ms is not None else \
                int.from_bytes(os.urandom(4), "little")
        super().__init__(codec, freshness=freshness, epoch_bits=epoch_bits)
        self.i_mac, self.mac_at = layout.i_mac, layout.mac_at
        self.full = freshness  # the next frame's 64-bit freshness value
        self._epoch_mask = (1 << epoch_bits) - 1
        self._mac = _Mac(key, codec.data_id, CLASSIC_HIGH_BYTES, layout.mac_bytes)
        self.authenticator = authenticator
        if authenticator is not None:
            self.auth_values: list[float] = [0.0] * len(authenticator.signals)
            self.auth_buffer = bytearray(authenticator.length)
            self._auth_seed = authenticator.crc_seed(None)  # the MAC covers the freshness

    @property
    def epoch(self) -> int:
        return (self.full >> self.codec.counter_width) & self._epoch_mask

    def pack(self) -> bytearray:
        codec, v = self.codec, self.values
        full = self.full
        self.full = full + 1
        epoch = (full >> codec.counter_width) & self._epoch_mask
        if epoch != self._epoch:
            self._epoch, self._seed = epoch, codec.crc_seed(epoch)
        v[codec.counter_index] = full & (codec.counter_modulus - 1)
        if self.authenticator is None:
            v[self.i_mac] = 0
            codec.encode(v, self.buffer, self._seed)  # lays the frame out; again with the MAC
            tag = self._mac.tag(full >> codec.counter_width,
                                memoryview(self.buffer)[1:self.mac_at])
            v[self.i_mac] = int.from_bytes(tag, "little")
            codec.encode(v, self.buffer, self._seed)
        else:
            codec.encode(v, self.buffer, self._seed)
            self._pack_authenticator(full)
        self.counter = (self.full & (codec.counter_modulus - 1))
        self.freshness = self.full & self._fv_mask
        return self.buffer

    def _pack_authenticator(self, full: int) -> None:
        auth, av = self.authenticator, self.auth_values
        assert auth is not None
        av[auth.counter_index] = full & (auth.counter_modulus - 1)
        av[self.i_mac] = 0
        auth.encode(av, self.auth_buffer, self._auth_seed)  # laid out; again with the MAC
        tag = self._mac.tag(full >> self.codec.counter_width, memoryview(self.buffer)[1:],
                            memoryview(self.auth_buffer)[1:self.mac_at])
        av[self.i_mac] = int.from_bytes(tag, "little")
        auth.encode(av, self.auth_buffer, self._auth_seed)


HELD_FRAMES = 4  # feedback frames waiting for their authenticator (a forged one cannot
# push the real one out at once; each authenticator costs at most this many MAC checks)


class ClassicSecuredReceiver(Receiver):
    """The secured classic profile's receiver: the bound receiver's freshness tracking (sync
    on the published epoch, counter steps up to ``max_delta``, REPLAYED/STALE, the guess after
    a silence), where every candidate freshness must also verify the MAC over its full 64-bit
    value (BAD_MAC otherwise).  The bits above the epoch come from the last accepted value, or
    at the first frame from this receiver's clock (``clock_ms``: the sender started its value
    at its own clock; within +-2^19 frames, 8.7 min).  Unlike the unkeyed bound stream it never
    drops its anchor after refused frames: a run of forged frames cannot make it re-sync on a
    forged epoch.  A real-time receiver (``sync_gap_ns`` not 0) also refuses a value more than
    ``ahead_ms`` ahead of its clock (a lockstep recording that ran ahead of time).

    ``authenticator`` (the MAC is in a frame of its own, sent right after the frame): the
    frame is given to ``hold`` and waits; ``authenticate`` with its authenticator frame pairs
    the two by the truncated freshness and judges the pair as one frame, as above (OK: the
    sample is in ``values``, its arrival in ``sample_ns``).  A held frame is refused
    UNAUTHENTICATED, never used, when its authenticator has not come within
    ``pair_window_ns`` of it (1.5 periods; real time only), when a frame that came after it
    is authenticated first, when the hold is full, or at the end (``expire(None)``); an
    authenticator that does not verify is refused BAD_MAC and its frame waits for its own.
    ``rejected``/``accepted`` count the frames, ``auth_rejected``/``auth_accepted`` the
    authenticator frames."""

    def __init__(self, codec: MessageCodec, key: bytes, epoch_bits: int, max_delta: int = 3,
                 clock_ms: Callable[[], int] | None = None, sync_gap_ns: int | None = None,
                 ahead_ms: int = 1000, authenticator: MessageCodec | None = None) -> None:
        layout = classic_layout(codec, authenticator)
        super().__init__(codec, max_delta, bound=True, epoch_bits=epoch_bits,
                         sync_gap_ns=sync_gap_ns, resync_after_failures=1 << 62)
        self.mac_at, self.mac_bytes = layout.mac_at, layout.mac_bytes
        self._mac = _Mac(key, codec.data_id, CLASSIC_HIGH_BYTES, layout.mac_bytes)
        self.clock_ms = clock_ms
        self.ahead_ms = ahead_ms if sync_gap_ns != 0 else None  # lockstep runs ahead
        self._fv_bits = codec.counter_width + epoch_bits
        self.full = -1  # the last accepted 64-bit freshness value
        self._candidate = -1  # the full value of the last candidate that verified
        self.authenticator = authenticator
        self.auth_accepted = 0
        self.auth_rejected = [0] * len(Status)
        self.sample_ns = 0  # arrival of the frame of the last authenticated pair
        # real time: an authenticator comes within 1.5 periods of its frame; lockstep has no
        # time (a loaded host may pause the sender between the two): 0, no time limit
        self.pair_window_ns = 0 if sync_gap_ns == 0 else \
            3 * (codec.cycle_time_ms or 1) * 1_000_000 // 2
        self._held = [bytearray(codec.length) for _ in range(HELD_FRAMES)]
        self._held_ns = [0] * HELD_FRAMES
        self._held_used = [False] * HELD_FRAMES
        self._auth: bytes | bytearray = b""  # the authenticator being paired
        self._auth_scratch: list[float] = [0.0] * len(authenticator.signals) \
            if authenticator is not None else []

    def _decode_at(self, data: bytes | bytearray, freshness: int) -> int:
        status = super()._decode_at(data, freshness)  # length, the epoch-bound CRC, ranges
        if status != _OK:
            return status
        if self.full >= 0:
            reference = self.full
        elif self.clock_ms is not None:
            reference = self.clock_ms()
        else:
            reference = 0
        full = _nearest(reference, freshness & self._fv_mask, self._fv_bits)
        if full <= self.full:
            if self.freshness >= 0:
                return _OK  # tracking: the caller names it REPLAYED/STALE, no MAC paid
            return Status.REPLAYED  # the guess after a silence never goes back in time
        if self.ahead_ms is not None and self.clock_ms is not None \
                and full > self.clock_ms() + self.ahead_ms:
            return Status.REPLAYED  # ahead of time: recorded from a lockstep run
        high = full >> self.codec.counter_width
        if self.authenticator is None:
            tag = self._mac.tag(high, memoryview(data)[1:self.mac_at])
            wire = data[self.mac_at:self.mac_at + self.mac_bytes]
        else:
            auth = self._auth
            tag = self._mac.tag(high, memoryview(data)[1:], memoryview(auth)[1:self.mac_at])
            wire = auth[self.mac_at:self.mac_at + self.mac_bytes]
        if tag != bytes(wire):
            return Status.BAD_MAC
        self._candidate = full
        return _OK

    def accept(self, data: bytes | bytearray, now_ns: int = 0) -> Status:
        status = super().accept(data, now_ns)
        if status == _OK:
            self.full = self._candidate
        return status

    # ------------------------------------------------------------ authenticator frames
    def hold(self, data: bytes | bytearray, now_ns: int) -> bool:
        """A frame that waits for its authenticator (``now_ns``: its arrival).  False: refused
        at once (wrong length, counted BAD_DLC).  A full hold refuses its oldest frame."""
        self.expire(now_ns)
        if len(data) != self.codec.length:
            self.rejected[Status.BAD_DLC] += 1
            return False
        used, held_ns = self._held_used, self._held_ns
        slot = used.index(False) if False in used else held_ns.index(min(held_ns))
        if used[slot]:
            self.rejected[Status.UNAUTHENTICATED] += 1  # pushed out before its authenticator
        self._held[slot][:] = data
        held_ns[slot], used[slot] = now_ns, True
        return True

    @property
    def held(self) -> int:
        """Frames waiting for their authenticator (neither accepted nor refused yet)."""
        return sum(self._held_used)

    def expire(self, now_ns: int | None) -> int:
        """Refuse (UNAUTHENTICATED) the held frames whose authenticator is overdue at
        ``now_ns`` (None: all of them, at the end of a run); returns how many."""
        n = 0
        window = self.pair_window_ns
        if now_ns is not None and not window:
            return 0
        for i, used in enumerate(self._held_used):
            if used and (now_ns is None or now_ns - self._held_ns[i] > window):
                self._held_used[i] = False
                n += 1
        self.rejected[Status.UNAUTHENTICATED] += n
        return n

    def authenticate(self, auth: bytes | bytearray, now_ns: int) -> Status:
        """One authenticator frame (``now_ns``: its arrival): paired with the held frames of
        its truncated freshness, newest first; the first pair that verifies is accepted.
        Returns the verdict for the authenticator (OK: the sample is in ``values``)."""
        a = self.authenticator
        if a is None:
            raise TypeError(f"{self.codec.name}: its MAC is in the frame, no authenticator")
        self.expire(now_ns)
        status: int = a.decode(auth, self._auth_scratch)  # its own E2E: length, CRC, ranges
        if status != _OK:
            self.auth_rejected[status] += 1
            return Status(status)
        counter = int(self._auth_scratch[a.counter_index])
        status = Status.STALE if counter == self.last_counter else Status.UNAUTHENTICATED
        self._auth = auth
        order = sorted((i for i, u in enumerate(self._held_used) if u),
                       key=self._held_ns.__getitem__, reverse=True)
        for i in order:
            frame = self._held[i]
            if self.codec.wire_counter(frame) != counter:
                continue
            verdict = self.accept(frame, self._held_ns[i])
            if verdict == Status.BAD_MAC:
                # the authenticator's fault, not the frame's: it waits for its own
                self.rejected[Status.BAD_MAC] -= 1
                status = Status.BAD_MAC
                continue
            self._held_used[i] = False  # judged: accepted, or refused with its reason
            status = verdict
            if verdict == _OK:
                self.sample_ns = sample = self._held_ns[i]
                self.auth_accepted += 1
                for j, used in enumerate(self._held_used):  # overtaken: never authenticated
                    if used and self._held_ns[j] <= sample:
                        self._held_used[j] = False
                        self.rejected[Status.UNAUTHENTICATED] += 1
                return _OK
        self.auth_rejected[status] += 1
        return Status(status)
