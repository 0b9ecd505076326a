"""Dynamic DAQ lists (XCP 1.x): FREE_DAQ, ALLOC_*, SET_DAQ_PTR, WRITE_DAQ, the list modes and
START_STOP_*, and the sampling itself.

Identification field: absolute ODT number (the PID), counted over all lists in order.  The
first ODT of a timestamped list carries a 4-byte timestamp in microseconds after its PID: the
time of the event (for the cycle's events, the cycle's wake-up), on GET_DAQ_CLOCK's clock.
Event channels: 0, every cycle (1 kHz); 1, every 10 ms.  Starting a list is refused
(ERR_DAQ_CONFIG) when its frames would take the bus past its budget, on top of the DBC's
cyclic traffic.

Sampling and sending are apart: ``sample`` (in the cycle, after the torque frame) copies
the entries into each list's DTO buffers, allocated with their frames when the list starts,
and marks the list due; ``flush`` (the idle part of the cycle) sends the due lists' frames.
So the cycle pays for a few byte copies, never for the bus.
"""

from __future__ import annotations

from collections.abc import Callable

from controller.xcp.protocol import (
    DAQ_MODE_DIRECTION_STIM,
    DAQ_MODE_PID_OFF,
    DAQ_MODE_RUNNING,
    DAQ_MODE_SELECTED,
    DAQ_MODE_TIMESTAMP,
    MAX_DTO,
    U16,
    U32,
    Cmd,
    Err,
    XcpError,
    need,
    positive,
    u16,
    u32,
)

MAX_DAQ = 8
MAX_ODT_PER_LIST = 32
MAX_ENTRIES_PER_ODT = MAX_DTO - 1  # one byte each at least, after the PID
MAX_PID = 0xFB  # PIDs 0xFC..0xFF are the CTO packets'
TIMESTAMP_SIZE = 4
EVENT_NAMES = ("cycle_1ms", "cycle_10ms")
EVENT_PERIODS_MS = (1, 10)
# DAQ_PROPERTIES: dynamic config, prescaler, timestamps; DAQ_KEY_BYTE: absolute ODT number
DAQ_PROPERTIES = 0x01 | 0x02 | 0x10
DAQ_KEY_BYTE = 0x00
# 4 bytes, unit 1 us, not TIMESTAMP_FIXED (0x08): a list carries them when its mode asks
# (SET_DAQ_LIST_MODE 0x10), as pyxcp expects of a slave that does not say FIXED; FIXED would
# make every list carry them, the mode bit notwithstanding
TIMESTAMP_MODE = 0x04 | (3 << 4)
TIMESTAMP_TICKS = 1


def frame_bits_worst_case(data_bytes: int) -> int:
    """Classic CAN, 11-bit ID, worst-case stuffing (uwarm_hil.bus.busload's rule; a test keeps
    the two equal)."""
    n = 8 * data_bytes
    return n + 47 + (34 + n - 1) // 4


class Entry:
    __slots__ = ("address", "extension", "size")

    def __init__(self) -> None:
        self.address = self.extension = self.size = 0


class DaqList:
    __slots__ = ("odts", "mode", "event", "prescaler", "priority", "countdown", "first_pid",
                 "buffers", "copies", "senders", "stamp_at", "due")

    def __init__(self) -> None:
        self.odts: list[list[Entry]] = []
        self.mode = 0
        self.event = 0xFFFF  # none yet
        self.prescaler = 1
        self.priority = 0
        self.countdown = 0
        self.first_pid = 0
        self.buffers: list[bytearray] = []  # one DTO per ODT, from START on
        # every entry of every ODT: (its bytes in its DTO, its bytes in the slave's memory);
        # views made at START: ``dst[:] = src`` is one copy (a slice of a bytearray per
        # entry made three times the cost, measured)
        self.copies: list[tuple[memoryview, memoryview]] = []
        self.senders: list[Callable[[], object]] = []  # one per DTO, sends it as it is
        self.stamp_at = -1  # offset of the timestamp in the first DTO (-1: none)
        self.due = False  # sampled, not sent yet

    @property
    def running(self) -> bool:
        return bool(self.mode & DAQ_MODE_RUNNING)

    def dto_size(self, odt: int) -> int:
        header = 0 if self.mode & DAQ_MODE_PID_OFF else 1
        stamp = TIMESTAMP_SIZE if odt == 0 and self.mode & DAQ_MODE_TIMESTAMP else 0
        return header + stamp + sum(e.size for e in self.odts[odt])


# resolves (extension, address, size) to (buffer, offset), or raises XcpError
Resolver = Callable[[int, int, int], tuple[memoryview, int]]
# turns a DTO buffer into the function that sends its bytes as they are at the call (built
# once at START, called every sample: no frame is built in the loop)
Framer = Callable[[bytearray], Callable[[], object]]


class DaqConfig:
    """The dynamic configuration: FREE_DAQ, ALLOC_*, SET_DAQ_PTR, WRITE_DAQ, the list modes."""

    def __init__(self, resolve: Resolver) -> None:
        self.resolve = resolve
        self.lists: list[DaqList] = []
        self.stage = 0  # 0 freed, 1 lists allocated, 2 ODTs, 3 entries (the order required)
        self.ptr: tuple[int, int, int] | None = None  # list, odt, entry

    @property
    def running(self) -> bool:
        return any(d.running for d in self.lists)

    def _list(self, number: int) -> DaqList:
        if number >= len(self.lists):
            raise XcpError(Err.OUT_OF_RANGE, f"DAQ list {number} not allocated "
                           f"({len(self.lists)} are)")
        return self.lists[number]

    def configure(self, cmd: Cmd, data: bytes) -> bytes:
        handler = {Cmd.FREE_DAQ: self._free, Cmd.ALLOC_DAQ: self._alloc_daq,
                   Cmd.ALLOC_ODT: self._alloc_odt, Cmd.ALLOC_ODT_ENTRY: self._alloc_entries,
                   Cmd.SET_DAQ_PTR: self._set_ptr, Cmd.WRITE_DAQ: self._write_daq,
                   Cmd.SET_DAQ_LIST_MODE: self._set_mode,
                   Cmd.GET_DAQ_LIST_MODE: self._get_mode}.get(cmd)
        if handler is None:
            raise XcpError(Err.CMD_UNKNOWN, f"{cmd.name} is not a DAQ command here")
        return handler(data)

    def _free(self, data: bytes) -> bytes:
        self.lists, self.stage, self.ptr = [], 0, None
        return positive()

    def _set_ptr(self, data: bytes) -> bytes:
        need(data, 6, Cmd.SET_DAQ_PTR)
        d = self._list(u16(data, 2))
        if data[4] >= len(d.odts) or data[5] >= len(d.odts[data[4]]):
            raise XcpError(Err.OUT_OF_RANGE, f"no entry {data[5]} in ODT {data[4]}")
        if d.running:
            raise XcpError(Err.DAQ_ACTIVE, "the list is running")
        self.ptr = (u16(data, 2), data[4], data[5])
        return positive()

    def _get_mode(self, data: bytes) -> bytes:
        need(data, 4, Cmd.GET_DAQ_LIST_MODE)
        d = self._list(u16(data, 2))
        return positive(d.mode, 0, 0) + U16.pack(d.event) + bytes((d.prescaler, d.priority))

    def _alloc_daq(self, data: bytes) -> bytes:
        need(data, 4, Cmd.ALLOC_DAQ)
        count = u16(data, 2)
        if self.stage > 1 or self.running:
            raise XcpError(Err.SEQUENCE, "ALLOC_DAQ after ALLOC_ODT: FREE_DAQ first")
        if count > MAX_DAQ:
            raise XcpError(Err.MEMORY_OVERFLOW, f"{count} DAQ lists: at most {MAX_DAQ}")
        self.lists = [DaqList() for _ in range(count)]
        self.stage = 1
        return positive()

    def _in_stage(self, data: bytes, cmd: Cmd, length: int, stage: int,
                  why: str) -> DaqList:
        """The list an ALLOC_ODT (stage 2) or ALLOC_ODT_ENTRY (3) is for, in the order the
        standard requires: each step after the one before, repeated, never back."""
        need(data, length, cmd)
        d = self._list(u16(data, 2))
        if self.stage not in (stage - 1, stage):
            raise XcpError(Err.SEQUENCE, why)
        return d

    def _alloc_odt(self, data: bytes) -> bytes:
        d = self._in_stage(data, Cmd.ALLOC_ODT, 5, 2, "ALLOC_ODT needs ALLOC_DAQ first, and "
                           "comes before ALLOC_ODT_ENTRY")
        count = data[4]
        if d.odts or count > MAX_ODT_PER_LIST or \
                sum(len(x.odts) for x in self.lists) + count > MAX_PID + 1:
            raise XcpError(Err.MEMORY_OVERFLOW, f"{count} ODTs: at most {MAX_ODT_PER_LIST} "
                           "per list, once")
        d.odts = [[] for _ in range(count)]
        self.stage = 2
        return positive()

    def _alloc_entries(self, data: bytes) -> bytes:
        d = self._in_stage(data, Cmd.ALLOC_ODT_ENTRY, 6, 3, "ALLOC_ODT_ENTRY needs ALLOC_ODT "
                           "first")
        odt, count = data[4], data[5]
        if odt >= len(d.odts):
            raise XcpError(Err.OUT_OF_RANGE, f"ODT {odt} not allocated")
        if d.odts[odt] or count > MAX_ENTRIES_PER_ODT:
            raise XcpError(Err.MEMORY_OVERFLOW, f"{count} entries: at most "
                           f"{MAX_ENTRIES_PER_ODT} per ODT, once")
        d.odts[odt] = [Entry() for _ in range(count)]
        self.stage = 3
        return positive()

    def _write_daq(self, data: bytes) -> bytes:
        need(data, 8, Cmd.WRITE_DAQ)
        if self.ptr is None:
            raise XcpError(Err.SEQUENCE, "WRITE_DAQ before SET_DAQ_PTR")
        n, odt, entry = self.ptr
        d = self.lists[n]
        if entry >= len(d.odts[odt]):
            raise XcpError(Err.OUT_OF_RANGE, f"ODT {odt} of list {n} has "
                           f"{len(d.odts[odt])} entries")
        size, ext, address = data[2], data[3], u32(data, 4)
        if data[1] != 0xFF:
            raise XcpError(Err.OUT_OF_RANGE, "bit-wise entries are not supported")
        if not 1 <= size <= MAX_ENTRIES_PER_ODT:
            raise XcpError(Err.OUT_OF_RANGE, f"entry size {size}: 1..{MAX_ENTRIES_PER_ODT}")
        self.resolve(ext, address, size)  # readable memory, or refused now
        e = d.odts[odt][entry]
        e.address, e.extension, e.size = address, ext, size
        self.ptr = (n, odt, entry + 1)
        return positive()

    def _set_mode(self, data: bytes) -> bytes:
        need(data, 8, Cmd.SET_DAQ_LIST_MODE)
        d = self._list(u16(data, 2))
        mode, event, prescaler = data[1], u16(data, 4), data[6]
        if mode & DAQ_MODE_DIRECTION_STIM:
            raise XcpError(Err.MODE_NOT_VALID, "STIM is not supported")
        if event >= len(EVENT_NAMES):
            raise XcpError(Err.OUT_OF_RANGE, f"event channel {event}: 0..{len(EVENT_NAMES) - 1}")
        if prescaler < 1:
            raise XcpError(Err.OUT_OF_RANGE, "prescaler 0")
        if d.running:
            raise XcpError(Err.DAQ_ACTIVE, "the list is running")
        keep = d.mode & DAQ_MODE_SELECTED
        d.mode = keep | (mode & (DAQ_MODE_TIMESTAMP | DAQ_MODE_PID_OFF))
        d.event, d.prescaler, d.priority = event, prescaler, data[7]
        return positive()


class DaqProcessor(DaqConfig):
    """The configuration, and starting, stopping and sampling the lists."""

    def __init__(self, resolve: Resolver, rate_hz: float, bus_bits_per_s: float,
                 budget_bits_per_s: float) -> None:
        """``bus_bits_per_s``: what the DBC's cyclic traffic already takes (worst case);
        ``budget_bits_per_s``: what the bus may carry in all."""
        super().__init__(resolve)
        self.framer: Framer | None = None  # the link's; without one, ``event`` hands DTOs out
        self.rate_hz = rate_hz
        self.bus_bits_per_s = bus_bits_per_s
        self.budget_bits_per_s = budget_bits_per_s
        self.samples = 0  # DTOs sent
        self.live = False  # a list runs (``running``, kept after each command: the cycle's
        # check is one attribute, not a walk over the lists)

    def command(self, cmd: Cmd, data: bytes) -> bytes:
        try:
            return self._command(cmd, data)
        finally:
            self.live = self.running

    def _command(self, cmd: Cmd, data: bytes) -> bytes:
        if cmd == Cmd.START_STOP_DAQ_LIST:
            need(data, 4, cmd)
            return self._start_stop(data[1], u16(data, 2))
        if cmd == Cmd.START_STOP_SYNCH:
            need(data, 2, cmd)
            return self._synch(data[1])
        if cmd == Cmd.GET_DAQ_PROCESSOR_INFO:
            return positive(DAQ_PROPERTIES) + U16.pack(MAX_DAQ) + U16.pack(len(EVENT_NAMES)) \
                + bytes((0, DAQ_KEY_BYTE))
        if cmd == Cmd.GET_DAQ_RESOLUTION_INFO:
            return positive(1, MAX_ENTRIES_PER_ODT, 1, 0, TIMESTAMP_MODE) \
                + U16.pack(TIMESTAMP_TICKS)
        return self.configure(cmd, data)

    # ------------------------------------------------------------------ start, stop
    def load_bits_per_s(self, extra: DaqList | None = None) -> float:
        """Worst-case bits/s of the running lists' DTOs (and ``extra``'s, if started)."""
        total = 0.0
        for d in self.lists:
            if d.running or d is extra:
                rate = self.rate_hz / round(EVENT_PERIODS_MS[d.event] * 1e-3 * self.rate_hz)
                total += sum(frame_bits_worst_case(d.dto_size(i))
                             for i in range(len(d.odts))) * rate / d.prescaler
        return total

    def _check(self, n: int, d: DaqList) -> None:
        if d.event == 0xFFFF or not d.odts or not all(d.odts):
            raise XcpError(Err.DAQ_CONFIG, f"DAQ list {n} has no event or an empty ODT")
        for i, odt in enumerate(d.odts):
            if any(e.size == 0 for e in odt):
                raise XcpError(Err.DAQ_CONFIG, f"list {n} ODT {i} has an entry not written")
            if d.dto_size(i) > MAX_DTO:
                raise XcpError(Err.DAQ_CONFIG, f"list {n} ODT {i}: {d.dto_size(i)} bytes > "
                               f"{MAX_DTO}")
        bits = self.bus_bits_per_s + self.load_bits_per_s(extra=d)
        if bits > self.budget_bits_per_s:
            raise XcpError(Err.DAQ_CONFIG, f"list {n} would take the bus to {bits:.0f} bit/s,"
                           f" over its budget of {self.budget_bits_per_s:.0f}")

    def _prepare(self, d: DaqList) -> None:
        """Buffers, copy plans and frames, once, at START (the loop allocates nothing)."""
        d.buffers, d.copies = [], []
        pid_off = bool(d.mode & DAQ_MODE_PID_OFF)
        d.stamp_at = (0 if pid_off else 1) if d.mode & DAQ_MODE_TIMESTAMP else -1
        for i, odt in enumerate(d.odts):
            buf = bytearray(d.dto_size(i))
            at = 0 if pid_off else 1
            if at:
                buf[0] = d.first_pid + i
            if i == 0 and d.stamp_at >= 0:
                at += TIMESTAMP_SIZE
            for e in odt:
                src, offset = self.resolve(e.extension, e.address, e.size)
                d.copies.append((memoryview(buf)[at:at + e.size],
                                 src[offset:offset + e.size]))
                at += e.size
            d.buffers.append(buf)
        framer = self.framer
        d.senders = [framer(buf) for buf in d.buffers] if framer is not None else []
        d.due = False

    def _pids(self) -> None:
        pid = 0
        for d in self.lists:
            d.first_pid = pid
            pid += len(d.odts)

    def _start_stop(self, mode: int, n: int) -> bytes:
        d = self._list(n)
        self._pids()
        if mode == 0:
            d.mode &= ~DAQ_MODE_RUNNING
        elif mode == 1:
            self._check(n, d)
            self._prepare(d)
            d.countdown = 0
            d.mode |= DAQ_MODE_RUNNING
        elif mode == 2:
            self._check(n, d)
            d.mode |= DAQ_MODE_SELECTED
        else:
            raise XcpError(Err.MODE_NOT_VALID, f"START_STOP_DAQ_LIST mode {mode}")
        return positive(d.first_pid)

    def _synch(self, mode: int) -> bytes:
        if mode == 0:
            for d in self.lists:
                d.mode &= ~(DAQ_MODE_RUNNING | DAQ_MODE_SELECTED)
            return positive()
        if mode not in (1, 2):
            raise XcpError(Err.MODE_NOT_VALID, f"START_STOP_SYNCH mode {mode}")
        chosen = [(n, d) for n, d in enumerate(self.lists) if d.mode & DAQ_MODE_SELECTED]
        if mode == 1:
            for n, d in chosen:  # all checked together: the budget of all of them
                self._check(n, d)
                d.mode |= DAQ_MODE_RUNNING
            for _, d in chosen:
                self._prepare(d)
                d.countdown = 0
        for _, d in chosen:
            if mode == 2:
                d.mode &= ~DAQ_MODE_RUNNING
            d.mode &= ~DAQ_MODE_SELECTED
        return positive()

    def stop_all(self) -> None:
        for d in self.lists:
            d.mode &= ~(DAQ_MODE_RUNNING | DAQ_MODE_SELECTED)
        self.live = False

    # ------------------------------------------------------------------ sampling
    def sample(self, channel: int, timestamp_us: int) -> None:
        """The event ``channel`` happened: every running list on it copies its entries into
        its DTOs (and the event's time into the first), to be sent by ``flush``."""
        for d in self.lists:
            if not d.mode & DAQ_MODE_RUNNING or d.event != channel:
                continue
            if d.countdown > 0:
                d.countdown -= 1
                continue
            d.countdown = d.prescaler - 1
            if d.stamp_at >= 0:
                U32.pack_into(d.buffers[0], d.stamp_at, timestamp_us & 0xFFFFFFFF)
            for dst, src in d.copies:
                dst[:] = src
            d.due = True

    def flush(self) -> int:
        """Send the sampled DTOs (the link's frames), list by list; how many were sent."""
        sent = 0
        for d in self.lists:
            if d.due:
                d.due = False
                if not d.mode & DAQ_MODE_RUNNING:
                    continue  # stopped since: after STOP's answer, no DTO of it
                for send in d.senders:
                    send()
                sent += len(d.senders)
        self.samples += sent
        return sent

    def event(self, channel: int, timestamp_us: int, emit: Callable[[bytearray], None]) -> None:
        """``sample`` and hand each DTO to ``emit`` at once (no framer: the slave alone)."""
        self.sample(channel, timestamp_us)
        for d in self.lists:
            if d.due:
                d.due = False
                for buf in d.buffers:
                    emit(buf)
                    self.samples += 1
