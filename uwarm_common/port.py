"""A role's end of the bus: receive that never raises, send with errors counted, arrival times.

python-can raises out of ``recv`` for datagrams its own receiver rejects (a DLC that does not
match the data, an 11-bit ID >= 0x800, ...); one such frame must not stop a 1 kHz loop, so
every receive error is counted, its text kept, and the read goes on at the next cycle.

Second-talker detection: CAN has no sender address, so a node notices another sender by
what it sees.

* ``OwnIdWatch``: frames on an ID only we send.  Where the bus loops our own frames back
  (udp_multicast) each must be byte-equal to one we sent recently; any other frame on our ID
  was sent by someone else.
* ``InterleaveWatch``: a peer's stream that suddenly carries repeats, replays, counter
  jumps or (secured profile) frames that fail their MAC: two senders interleaving.
  Isolated duplicates or reordering (a noisy bus) stay well under the threshold; an
  interleaved second stream makes every other frame one.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable, Sequence

import can

from uwarm_common.bus import id_filters
from uwarm_common.message_codec import Status
from uwarm_common.sockets import KernelDrops, grow_receive_buffer, socket_of
from uwarm_common.timing import now_ns
from uwarm_common.udp_wire import UdpWire

# A node's socket holds this much (about 1 s of the bus at 1 kHz) before the kernel drops:
# a stall of this shared VM (tens of ms) must not cost frames; what still overflows is
# counted (``socket_drops``).
RCVBUF_BYTES = 4 * 1024 * 1024


class BusPort:
    def __init__(self, bus: can.BusABC, clock: Callable[[], int] = now_ns) -> None:
        self.bus = bus
        self.clock = clock
        self.send_errors = 0
        self._receive_errors = 0
        self.error_frames = 0  # CAN error frames (socketcan reports them)
        self.discarded_before_start = 0
        self.last_error = ""
        self._offset_ns = wall_minus_monotonic_ns()
        self.receive_buffer_bytes = grow_receive_buffer(socket_of(bus), RCVBUF_BYTES)
        self._kernel = KernelDrops(bus)
        self.kernel_filters: list[int] | None = None  # IDs the kernel lets through, if set
        # udp_multicast: frames read and written without python-can's per-frame Python
        self.wire = UdpWire.of(bus)

    def receive_only(self, frame_ids: Iterable[int]) -> None:
        """SocketCAN: have the kernel deliver only these IDs (and error frames), so the
        node is not woken for the rest of the bus.  Other interfaces would filter in
        python-can, after the wake-up, and hide the frames nobody asked for from the count:
        there every frame is still read and judged (UNKNOWN_ID)."""
        if not type(self.bus).__module__.startswith("can.interfaces.socketcan"):
            return
        ids = sorted(set(frame_ids))
        self.bus.set_filters(id_filters(ids))
        # python-can falls back to filtering in user space (and logs it) if the kernel
        # refuses: only report filters the kernel took
        self.kernel_filters = ids if getattr(self.bus, "_is_filtered", False) else None

    def recv(self, timeout: float) -> can.Message | None:
        try:
            if self.wire is not None:
                return self.wire.recv(timeout)
            return self.bus.recv(timeout)
        except Exception as exc:  # noqa: BLE001 - any receive-side failure is one bad frame
            self._receive_errors += 1
            self.last_error = f"{type(exc).__name__}: {exc}"
            return None

    def rehearse(self) -> None:
        """The receive path once, taking nothing (udp_multicast's fast path; else nothing)."""
        if self.wire is not None:
            self.wire.rehearse()

    def discard_backlog(self, limit: int = 1_000_000) -> int:
        """Drop (and count) what queued up while the node was setting up: frames sent before
        it took part are not this session's, and judging them by the protocol reads a
        socket-buffer overflow as CRC errors and counter jumps (a restarted node faulted
        so).  Called once, right before the first cycle; returns how many."""
        n = 0
        while n < limit and self.recv(0.0) is not None:
            n += 1
        self.discarded_before_start += n
        return n

    def socket_drops(self) -> int | None:
        """Frames the kernel dropped on our socket (buffer full) since we opened it; None
        where the interface cannot tell.  Reads /proc: call it at the end, not per cycle."""
        return self._kernel.since_start()

    @property
    def receive_errors(self) -> int:
        """Frames python-can could not hand us (counted as rejected): raised from ``recv``
        here, or skipped by a tolerant bus (uwarm_common.bus.TolerantUdpMulticastBus)."""
        return self._receive_errors + getattr(self.bus, "undecodable", 0)

    def send(self, msg: can.Message) -> bool:
        try:
            self.bus.send(msg)
        except (can.CanError, OSError, ValueError) as exc:
            self.send_errors += 1  # counted; a bus that keeps failing stales the peer
            self.last_error = f"send: {type(exc).__name__}: {exc}"
            return False
        return True

    def sender(self, msg: can.Message) -> Callable[[], bool]:
        """``send(msg)`` as a function of no arguments for a preallocated frame whose data the
        loop overwrites in place (its other fields fixed from now on): on udp_multicast the
        datagram is built from a template instead of python-can's pack per frame."""
        fast = self.wire.sender(msg) if self.wire is not None else None
        if fast is None:
            bus = self.bus

            def fast() -> None:  # the bus's ``send`` looked up per frame: a test (or a fault
                bus.send(msg)  # injector) that replaces it later sees every frame

        def send() -> bool:
            try:
                fast()
            except (can.CanError, OSError, ValueError) as exc:
                self.send_errors += 1
                self.last_error = f"send: {type(exc).__name__}: {exc}"
                return False
            return True
        return send

    def arrival_ns(self, msg: can.Message) -> int:
        """When the frame arrived, on CLOCK_MONOTONIC: the kernel's receive timestamp where
        the interface gives one, else now."""
        ts = msg.timestamp
        return int(ts * 1e9) - self._offset_ns if ts else self.clock()

    def resync_clock(self) -> None:
        """Re-measure the wall/monotonic offset (NTP may slew the wall clock)."""
        self._offset_ns = wall_minus_monotonic_ns()


def wall_minus_monotonic_ns(tries: int = 5) -> int:
    """CLOCK_REALTIME - CLOCK_MONOTONIC, what turns a kernel receive stamp (wall time) into
    our clock: of a few readings, the one whose two monotonic reads bracket the wall read
    most tightly.  A single pair of reads is off by any preemption between them (ms on
    this VM), and so is every arrival stamp until the next re-measure (feedback ages, the
    latency the observer compensates, the feedback clock's grid)."""
    best_ns, offset = -1, 0
    for _ in range(tries):
        before = now_ns()
        wall = time.time_ns()
        after = now_ns()
        if best_ns < 0 or after - before < best_ns:
            best_ns, offset = after - before, wall - (before + after) // 2
    return offset


def is_classic_data(msg: can.Message) -> bool:
    """Only classic 11-bit data frames carry our protocol; everything else is rejected."""
    return not (msg.is_error_frame or msg.is_remote_frame or msg.is_fd or msg.is_extended_id)


def is_protocol_data(msg: can.Message, fd_ids: frozenset[int]) -> bool:
    """An 11-bit data frame of the right kind: CAN FD on ``fd_ids`` (the secured profile's
    cyclic frames), classic everywhere else."""
    return not (msg.is_error_frame or msg.is_remote_frame or msg.is_extended_id) \
        and msg.is_fd == (msg.arbitration_id in fd_ids)


def message_for(frame_id: int, length: int, fd: bool = False) -> can.Message:
    """A preallocated frame whose data the loop overwrites in place (``fd``: a CAN FD frame
    with bit-rate switch, the secured profile's)."""
    return can.Message(arbitration_id=frame_id, is_extended_id=False, data=bytearray(length),
                       is_fd=fd, bitrate_switch=fd)


class LinkCounts:
    """What both DBC links count of the frames they read beside their receivers' verdicts
    (one home for both nodes' shape): frames judged, non-data frames, unknown IDs, a second
    sender on our own cyclic ID, frames on our status IDs we did not send, our own echoes."""

    port: BusPort

    def count_frames(self) -> None:
        self.handled = 0  # frames ``handle`` judged: each lands in exactly one count
        self.unknown_id = self.not_data = 0
        self.foreign = 0  # frames on our own cyclic ID that we did not send
        self.not_ours = 0  # frames on our status/challenge IDs we did not send
        self.own_echo = 0  # our own frames looped back

    def not_data_frame(self, msg: can.Message) -> None:
        """A remote, error or otherwise non-data frame: rejected (NOT_DATA)."""
        if msg.is_error_frame:
            self.port.error_frames += 1
        self.not_data += 1

    def rejected_by_reason(self, per_status: Iterable[Sequence[int]],
                           mac_over_budget: int) -> dict[str, int]:
        """Every frame rejected, by reason: the receivers' ``rejected`` (per ``Status``)
        summed, then what the link counted itself."""
        rows = list(per_status)
        out = {Status(i).name: sum(r[i] for r in rows) for i in range(1, len(Status))}
        out["UNKNOWN_ID"] += self.unknown_id
        out["NOT_DATA"] += self.not_data
        out["RECEIVE_ERROR"] = self.port.receive_errors
        out["MAC_BUDGET"] = mac_over_budget
        out["FOREIGN_SENDER"] = self.foreign
        out["NOT_OURS"] = self.not_ours
        return out


# ------------------------------------------------------------------ who else talks
# BAD_MAC (secured profile): a frame with a valid CRC that fails its MAC was made by a sender
# without the key (corruption that slips past the CRC-8 is ~1 in 256 corrupted frames)
SUSPICIOUS = frozenset((Status.STALE, Status.REPLAYED, Status.COUNTER_JUMP, Status.BAD_MAC))


class OwnIdWatch:
    def __init__(self, remember: int = 16) -> None:
        self._sent = [-1] * remember  # recent payloads as ints (no allocation per frame)
        self._next = 0
        self.foreign = 0

    def sent(self, data: bytes | bytearray) -> None:
        self._sent[self._next] = int.from_bytes(data, "little") | (len(data) << 512)
        self._next = (self._next + 1) % len(self._sent)

    def seen(self, data: bytes | bytearray) -> bool:
        """A frame on our own ID arrived; True if we did not send it."""
        if (int.from_bytes(data, "little") | (len(data) << 512)) in self._sent:
            return False
        self.foreign += 1
        return True


class InterleaveWatch:
    """Armed once ``window`` frames of the stream have been accepted: at start-up a node finds
    the peer's frames queued from before it listened (old epochs, REPLAYED), not a second
    talker."""

    def __init__(self, window: int = 64, threshold: int = 8) -> None:
        self._ring = [False] * window
        self._next = 0
        self._count = 0
        self.threshold = threshold
        self.tripped = 0
        self._warmup = window

    def observe(self, status: int) -> bool:
        """One frame's verdict on the watched stream; True when the window says conflict."""
        if self._warmup:
            self._warmup -= status == Status.OK
            return False
        suspicious = status in SUSPICIOUS
        ring, i = self._ring, self._next
        self._count += suspicious - ring[i]
        ring[i] = suspicious
        self._next = (i + 1) % len(ring)
        if self._count >= self.threshold:
            self.tripped += 1
            return True
        return False
