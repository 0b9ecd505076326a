"""The XCP command processor: one command packet in, its response packets out.

No I/O and no clock of its own: the caller passes ``now_us`` and sends what comes back.
Calibration is staged, never applied here: a DOWNLOAD (or a page command) that passes every
check leaves a ``Staged`` (the new configuration and its changes) for the caller to apply
at a cycle boundary.  Checks, in order: connected (else silence, as the standard says),
CAL/PAG unlocked (ERR_ACCESS_LOCKED), the address writable (ERR_WRITE_PROTECTED: the
reference page, measurements, the A2L) and inside a segment (ERR_OUT_OF_RANGE), every value
within its limits (ERR_OUT_OF_RANGE), and, while the controller is ACTIVE, only parameters
marked live-safe (ERR_WRITE_PROTECTED).  Each refusal keeps its reason in ``last_refusal``.

Seed & key: a 6-byte random seed per GET_SEED; the key is the first 6 bytes of
AES-CMAC(operator key, "uwarm-xcp-unlock" | resource | seed).  A wrong key disconnects (the
standard's rule), so every guess costs a new CONNECT and a new seed.
"""

from __future__ import annotations

import zlib
from collections.abc import Callable
from typing import NamedTuple

from controller.config import ControllerConfig
from controller.xcp.daq import EVENT_NAMES, EVENT_PERIODS_MS, DaqProcessor
from controller.xcp.memory import (
    CAL_BASE,
    ID_BASE,
    MEAS_BASE,
    MEASUREMENT_LAYOUT,
    CalibrationPages,
    Change,
    Characteristic,
)
from controller.xcp.protocol import (
    CHECKSUM_CRC_32,
    GET_ID_A2L_FILE,
    GET_ID_A2L_NAME,
    GET_ID_ASCII,
    MAX_BS,
    MAX_CTO,
    PAGE_ALL,
    PAGE_ECU,
    PAGE_XCP,
    SESSION_DAQ_RUNNING,
    Cmd,
    Err,
    Resource,
    XcpError,
    checksum_response,
    comm_mode_info_response,
    connect_response,
    daq_clock_response,
    error_packet,
    get_id_response,
    need,
    positive,
    status_response,
    u16,
    u32,
)
from uwarm_common.secoc import cmac

SEED_BYTES = 6
KEY_BYTES = 6
KEY_LABEL = b"uwarm-xcp-unlock"
MAX_CHECKSUM_BLOCK = 1 << 20
DAQ_COMMANDS = frozenset({Cmd.FREE_DAQ, Cmd.ALLOC_DAQ, Cmd.ALLOC_ODT, Cmd.ALLOC_ODT_ENTRY,
                          Cmd.SET_DAQ_PTR, Cmd.WRITE_DAQ, Cmd.SET_DAQ_LIST_MODE,
                          Cmd.GET_DAQ_LIST_MODE, Cmd.START_STOP_DAQ_LIST,
                          Cmd.START_STOP_SYNCH, Cmd.GET_DAQ_PROCESSOR_INFO,
                          Cmd.GET_DAQ_RESOLUTION_INFO})


def unlock_key(operator_key: bytes, resource: int, seed: bytes) -> bytes:
    """The key a master must send for ``seed`` (what a seed-and-key function computes)."""
    return cmac(operator_key, KEY_LABEL + bytes((resource,)) + seed)[:KEY_BYTES]


class Staged(NamedTuple):
    """A calibration that passed every check, for the caller to apply at a cycle boundary."""

    config: ControllerConfig
    changes: list[tuple[Characteristic, Change]]


class XcpSlave:
    def __init__(self, cfg: ControllerConfig, *, key: bytes | None, a2l: bytes,
                 a2l_name: str, active: Callable[[], bool], refresh: Callable[[], None],
                 seed: Callable[[int], bytes], bus_bits_per_s: float = 0.0,
                 budget_bits_per_s: float = 500_000.0, ident: str = "uwarm-hil") -> None:
        """``active``: the controller is ACTIVE now; ``refresh``: fill the measurement block
        (before it is read); ``seed``: n random bytes."""
        self.pages = CalibrationPages(cfg)
        self.measurements = bytearray(MEASUREMENT_LAYOUT.size)
        self.key = key
        self.a2l = a2l
        self.ident = {GET_ID_ASCII: ident.encode(), GET_ID_A2L_NAME: a2l_name.encode(),
                      GET_ID_A2L_FILE: a2l}
        self.id_area = b""  # what GET_ID put at ID_BASE
        self.active = active
        self.refresh = refresh
        self.seed_source = seed
        self.daq = DaqProcessor(self._resolve_daq, cfg.rate_hz, bus_bits_per_s,
                                budget_bits_per_s)
        self.connected = False
        self.locked = int(Resource.CAL_PAG)  # protected resources, still locked
        self.seed: bytes | None = None
        self.seed_resource = 0
        self.mta = 0
        self.ecu_page = 0
        self.xcp_page = 0
        self.block: bytearray | None = None  # a DOWNLOAD block in progress
        self.block_remaining = 0
        self.block_address = 0
        self.staged: Staged | None = None
        self.last_refusal = ""
        self.refusals = 0
        self.commands = 0

    # ------------------------------------------------------------------ entry point
    def handle(self, packet: bytes, now_us: int) -> list[bytes]:
        """The responses to one command packet ([] while disconnected, or mid-block)."""
        if not packet:
            return []
        self.commands += 1
        try:
            cmd = Cmd(packet[0])
        except ValueError:
            return self._refuse(XcpError(Err.CMD_UNKNOWN, f"command 0x{packet[0]:02X}"))
        if cmd == Cmd.CONNECT:
            return [self._connect()]
        if not self.connected:
            return []  # a disconnected slave answers CONNECT only
        if self.block is not None and cmd != Cmd.DOWNLOAD_NEXT:
            self.block = None  # an interrupted block is dropped, never written in part
            if cmd == Cmd.DOWNLOAD:
                return self._refuse(XcpError(Err.SEQUENCE, "DOWNLOAD in the middle of a "
                                             "block: DOWNLOAD_NEXT expected; nothing written"))
        try:
            return self._dispatch(cmd, packet, now_us)
        except XcpError as exc:
            return self._refuse(exc)

    def _refuse(self, exc: XcpError) -> list[bytes]:
        self.refusals += 1
        self.last_refusal = str(exc)
        return [error_packet(exc.code, exc.extra)]

    def _connect(self) -> bytes:
        self.connected = True
        self.locked = int(Resource.CAL_PAG)
        self.seed = None
        self.block = None
        return connect_response(Resource.CAL_PAG | Resource.DAQ)

    def _dispatch(self, cmd: Cmd, p: bytes, now_us: int) -> list[bytes]:
        if cmd == Cmd.DISCONNECT:
            self.connected = False
            self.daq.stop_all()
            return [positive()]
        if cmd == Cmd.GET_STATUS:
            session = SESSION_DAQ_RUNNING if self.daq.running else 0
            return [status_response(session, self.locked)]
        if cmd == Cmd.SYNCH:
            return [error_packet(Err.CMD_SYNCH)]
        if cmd == Cmd.GET_COMM_MODE_INFO:
            return [comm_mode_info_response()]
        if cmd == Cmd.GET_ID:
            need(p, 2, cmd)
            return [self._get_id(p[1])]
        if cmd == Cmd.GET_SEED:
            need(p, 3, cmd)
            return [self._get_seed(p[1], p[2])]
        if cmd == Cmd.UNLOCK:
            need(p, 2, cmd)
            return [self._unlock(p[1], p[2:])]
        if cmd == Cmd.SET_MTA:
            need(p, 8, cmd)
            self.mta = u32(p, 4)
            return [positive()]
        if cmd == Cmd.UPLOAD:
            need(p, 2, cmd)
            return self._upload(self.mta, p[1], advance=True)
        if cmd == Cmd.SHORT_UPLOAD:
            need(p, 8, cmd)
            if p[1] > MAX_CTO - 1:
                raise XcpError(Err.OUT_OF_RANGE, f"SHORT_UPLOAD of {p[1]} bytes: at most "
                               f"{MAX_CTO - 1}")
            return self._upload(u32(p, 4), p[1], advance=True)
        if cmd == Cmd.BUILD_CHECKSUM:
            need(p, 8, cmd)
            return [self._checksum(u32(p, 4))]
        if cmd == Cmd.DOWNLOAD:
            need(p, 2, cmd)
            return self._download(p[1], p[2:])
        if cmd == Cmd.DOWNLOAD_NEXT:
            need(p, 2, cmd)
            return self._download_next(p[1], p[2:])
        if cmd == Cmd.SHORT_DOWNLOAD:
            self._require_cal()
            need(p, 8, cmd)
            if p[1] > MAX_CTO - 8:
                raise XcpError(Err.OUT_OF_RANGE, f"SHORT_DOWNLOAD of {p[1]} bytes: at most "
                               f"{MAX_CTO - 8} on CAN (use SET_MTA + DOWNLOAD)")
            return [positive()]
        if cmd in (Cmd.SET_CAL_PAGE, Cmd.GET_CAL_PAGE, Cmd.COPY_CAL_PAGE):
            return [self._pages(cmd, p)]
        if cmd == Cmd.GET_DAQ_CLOCK:
            return [daq_clock_response(now_us)]
        if cmd == Cmd.GET_DAQ_EVENT_INFO:
            need(p, 4, cmd)
            return [self._event_info(u16(p, 2))]
        if cmd in DAQ_COMMANDS:
            return [self.daq.command(cmd, p)]
        raise XcpError(Err.CMD_UNKNOWN, f"{cmd.name} is not implemented")

    # ------------------------------------------------------------------ identification
    def _get_id(self, kind: int) -> bytes:
        text = self.ident.get(kind)
        if text is None:
            return get_id_response(0)  # no such identification: length 0
        self.id_area = text
        self.mta = ID_BASE
        return get_id_response(len(text))

    def _event_info(self, channel: int) -> bytes:
        if channel >= len(EVENT_NAMES):
            raise XcpError(Err.OUT_OF_RANGE, f"event channel {channel}")
        name = EVENT_NAMES[channel].encode()
        self.id_area, self.mta = name, ID_BASE
        # DAQ event, max 255 lists, its name's length, cycle, unit 1 ms (6), priority
        return positive(0x04, 0xFF, len(name), EVENT_PERIODS_MS[channel], 6, 0)

    # ------------------------------------------------------------------ seed & key
    def _get_seed(self, mode: int, resource: int) -> bytes:
        if mode != 0:
            raise XcpError(Err.OUT_OF_RANGE, "the seed fits one packet: GET_SEED mode 0 only")
        if resource not in (r.value for r in Resource):
            raise XcpError(Err.OUT_OF_RANGE, f"resource 0x{resource:02X}")
        if not self.locked & resource:
            return positive(0)  # not protected (or unlocked already): seed length 0
        if self.key is None:
            raise XcpError(Err.ACCESS_DENIED, "no operator key configured (--key-file): "
                           "calibration stays locked")
        self.seed = self.seed_source(SEED_BYTES)
        self.seed_resource = resource
        return positive(len(self.seed)) + self.seed

    def _unlock(self, length: int, key: bytes) -> bytes:
        if self.seed is None or self.key is None:
            raise XcpError(Err.SEQUENCE, "UNLOCK without GET_SEED")
        expected = unlock_key(self.key, self.seed_resource, self.seed)
        self.seed = None
        if length != KEY_BYTES or bytes(key[:KEY_BYTES]) != expected:
            self.connected = False  # the standard: a wrong key ends the session
            self.daq.stop_all()
            raise XcpError(Err.ACCESS_LOCKED, "wrong key: disconnected")
        self.locked &= ~self.seed_resource
        return positive(self.locked)

    def _require_cal(self) -> None:
        if self.locked & Resource.CAL_PAG:
            raise XcpError(Err.ACCESS_LOCKED, "calibration is locked: GET_SEED / UNLOCK first")

    # ------------------------------------------------------------------ memory
    def _read(self, address: int, n: int) -> bytes:
        end = address + n
        cal = self.pages.page(self.xcp_page)
        if address >= CAL_BASE and end <= CAL_BASE + len(cal):
            return bytes(cal[address - CAL_BASE:end - CAL_BASE])
        if address >= MEAS_BASE and end <= MEAS_BASE + len(self.measurements):
            self.refresh()
            return bytes(self.measurements[address - MEAS_BASE:end - MEAS_BASE])
        if address >= ID_BASE and end <= ID_BASE + len(self.id_area):
            return self.id_area[address - ID_BASE:end - ID_BASE]
        raise XcpError(Err.OUT_OF_RANGE, f"0x{address:08X}+{n} is not readable memory")

    def _resolve_daq(self, extension: int, address: int, size: int) -> tuple[memoryview, int]:
        """Where a DAQ entry reads from: the measurement block or the ECU's page."""
        end = address + size
        if address >= MEAS_BASE and end <= MEAS_BASE + len(self.measurements):
            return memoryview(self.measurements), address - MEAS_BASE
        if address >= CAL_BASE and end <= CAL_BASE + self.pages.size:
            return memoryview(self.pages.working), address - CAL_BASE
        raise XcpError(Err.OUT_OF_RANGE, f"0x{address:08X}+{size}: DAQ reads measurements "
                       "and calibration only")

    def _upload(self, address: int, n: int, advance: bool) -> list[bytes]:
        data = self._read(address, n)
        if advance:
            self.mta = address + n
        step = MAX_CTO - 1
        if n <= step:
            return [positive() + data]
        return [positive() + data[i:i + step] for i in range(0, n, step)]  # slave block mode

    def _checksum(self, size: int) -> bytes:
        if size == 0 or size > MAX_CHECKSUM_BLOCK:
            raise XcpError(Err.OUT_OF_RANGE, f"checksum block of {size} bytes",
                           extra=b"\x00\x00" + MAX_CHECKSUM_BLOCK.to_bytes(4, "little"))
        return checksum_response(CHECKSUM_CRC_32, zlib.crc32(self._read(self.mta, size)))

    def _download(self, n: int, data: bytes) -> list[bytes]:
        self._require_cal()
        first = MAX_CTO - 2
        if n == 0 or n > first * MAX_BS:
            raise XcpError(Err.OUT_OF_RANGE, f"DOWNLOAD of {n} bytes: 1..{first * MAX_BS}")
        self._check_writable(self.mta, n)
        if n <= first:
            if len(data) < n:
                raise XcpError(Err.CMD_SYNTAX, f"DOWNLOAD of {n} bytes carries {len(data)}")
            return self._write(self.mta, bytes(data[:n]))
        self.block = bytearray(data[:first])
        self.block_remaining = n - first
        self.block_address = self.mta
        return []  # master block mode: the answer comes after the last DOWNLOAD_NEXT

    def _download_next(self, remaining: int, data: bytes) -> list[bytes]:
        if self.block is None or remaining != self.block_remaining:
            expected = self.block_remaining if self.block is not None else 0
            self.block = None
            raise XcpError(Err.SEQUENCE, f"DOWNLOAD_NEXT with {remaining} bytes left, "
                           f"expected {expected}", extra=bytes((expected & 0xFF,)))
        take = min(remaining, MAX_CTO - 2)
        self.block += data[:take]
        self.block_remaining -= take
        if self.block_remaining:
            return []
        block, self.block = bytes(self.block), None
        return self._write(self.block_address, block)

    def _check_writable(self, address: int, n: int) -> None:
        end = address + n
        if address >= CAL_BASE and end <= CAL_BASE + self.pages.size:
            if self.xcp_page != 0:
                raise XcpError(Err.WRITE_PROTECTED, "the reference page (1) is read-only")
            return
        if MEAS_BASE <= address < MEAS_BASE + len(self.measurements) or \
                ID_BASE <= address < ID_BASE + max(1, len(self.id_area)):
            raise XcpError(Err.WRITE_PROTECTED, f"0x{address:08X} is read-only")
        raise XcpError(Err.OUT_OF_RANGE, f"0x{address:08X}+{n} is not calibration memory")

    def _write(self, address: int, data: bytes) -> list[bytes]:
        """One write, checked whole, then into the working page and staged."""
        pages = self.pages
        at = address - CAL_BASE
        cand = pages.candidate
        cand[:] = pages.working
        cand[at:at + len(data)] = data
        why = pages.out_of_limits(cand, at, len(data))
        if why:
            raise XcpError(Err.OUT_OF_RANGE, why)
        if self.ecu_page == 0:
            self._stage(pages.working, cand)
        pages.working[:] = cand
        self.mta = address + len(data)
        return [positive()]

    def _stage(self, old: bytes | bytearray, new: bytes | bytearray) -> None:
        """What the controller would run with after this: checked, then staged."""
        changes = self.pages.changes(old, new)
        if not changes:
            return
        if self.active():
            fixed = sorted({c.name for c, _ in changes if not c.live_safe})
            if fixed:
                raise XcpError(Err.WRITE_PROTECTED, f"{', '.join(fixed)} cannot change while "
                               "ACTIVE (not live-safe)")
        try:
            config = self.pages.config(new)
        except ValueError as exc:  # ConfigError is one
            raise XcpError(Err.OUT_OF_RANGE, f"not a valid configuration: {exc}") from None
        previous = self.staged.changes if self.staged is not None else []
        self.staged = Staged(config, previous + changes)

    def take_staged(self) -> Staged | None:
        staged, self.staged = self.staged, None
        return staged

    # ------------------------------------------------------------------ pages
    def _pages(self, cmd: Cmd, p: bytes) -> bytes:
        self._require_cal()
        if cmd == Cmd.GET_CAL_PAGE:
            need(p, 3, cmd)
            if p[1] not in (PAGE_ECU, PAGE_XCP):
                raise XcpError(Err.MODE_NOT_VALID, f"GET_CAL_PAGE mode 0x{p[1]:02X}")
            self._segment(p[2])
            return positive(0, 0, self.ecu_page if p[1] == PAGE_ECU else self.xcp_page)
        if cmd == Cmd.SET_CAL_PAGE:
            need(p, 4, cmd)
            mode, page = p[1], p[3]
            if not mode & (PAGE_ECU | PAGE_XCP):
                raise XcpError(Err.MODE_NOT_VALID, f"SET_CAL_PAGE mode 0x{mode:02X}")
            if not mode & PAGE_ALL:
                self._segment(p[2])
            self._page(page)
            if mode & PAGE_ECU and page != self.ecu_page:
                self._stage(self.pages.page(self.ecu_page), self.pages.page(page))
                self.ecu_page = page
            if mode & PAGE_XCP:
                self.xcp_page = page
            return positive()
        need(p, 5, cmd)
        for seg in (p[1], p[3]):
            self._segment(seg)
        self._page(p[2])
        self._page(p[4])
        if p[4] == 1:
            raise XcpError(Err.WRITE_PROTECTED, "the reference page (1) is read-only")
        if p[2] != p[4]:
            src, dst = self.pages.page(p[2]), self.pages.page(p[4])
            if self.ecu_page == p[4]:
                self._stage(dst, src)
            dst[:] = src
        return positive()

    @staticmethod
    def _segment(number: int) -> None:
        if number != 0:
            raise XcpError(Err.SEGMENT_NOT_VALID, f"segment {number}: there is only 0")

    @staticmethod
    def _page(number: int) -> None:
        if number not in (0, 1):
            raise XcpError(Err.PAGE_NOT_VALID, f"page {number}: 0 (working) or 1 (reference)")
