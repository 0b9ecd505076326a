"""The slave's memory side: reads, writes and the calibration pages, behind the command
processor (``controller.xcp.slave``, which checks the session and the lock first).

Calibration is staged, never applied here: a write (or a page command) that passes every
check leaves a ``Staged`` (the new configuration and its changes) for the caller to apply at
a cycle boundary.  Checks, in order: the address writable (ERR_WRITE_PROTECTED: the reference
page, measurements, the identification) and inside a segment (ERR_OUT_OF_RANGE), every value
within its limits (ERR_OUT_OF_RANGE), and, while the controller is ACTIVE, only parameters
marked live-safe (ERR_WRITE_PROTECTED).
"""

from __future__ import annotations

import zlib
from collections.abc import Callable
from typing import NamedTuple

from controller.config import ControllerConfig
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
    MAX_BS,
    MAX_CTO,
    PAGE_ALL,
    PAGE_ECU,
    PAGE_XCP,
    Cmd,
    Err,
    XcpError,
    checksum_response,
    need,
    positive,
)

MAX_CHECKSUM_BLOCK = 1 << 20


class Staged(NamedTuple):
    """A calibration that passed every check, for the caller to apply at a cycle boundary."""

    config: ControllerConfig
    changes: list[tuple[Characteristic, Change]]


class SlaveMemory:
    def __init__(self, cfg: ControllerConfig, active: Callable[[], bool],
                 refresh: Callable[[], None]) -> None:
        """``active``: the controller is ACTIVE now; ``refresh``: fill the measurement block
        (before it is read)."""
        self.pages = CalibrationPages(cfg)
        self.measurements = bytearray(MEASUREMENT_LAYOUT.size)
        self.active = active
        self.refresh = refresh
        self.id_area = b""  # what GET_ID put at ID_BASE
        self.mta = 0
        self.ecu_page = 0
        self.xcp_page = 0
        self.block: bytearray | None = None  # a DOWNLOAD block in progress
        self.block_remaining = 0
        self.block_address = 0
        self.staged: Staged | None = None

    # ------------------------------------------------------------------ memory
    def read(self, address: int, n: int) -> bytes:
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

    def resolve_daq(self, extension: int, address: int, size: int) -> tuple[memoryview, int]:
        """Where a DAQ entry reads from: the measurement block or the ECU's page."""
        end = address + size
        if address >= MEAS_BASE and end <= MEAS_BASE + len(self.measurements):
            return memoryview(self.measurements), address - MEAS_BASE
        if address >= CAL_BASE and end <= CAL_BASE + self.pages.size:
            return memoryview(self.pages.working), address - CAL_BASE
        raise XcpError(Err.OUT_OF_RANGE, f"0x{address:08X}+{size}: DAQ reads measurements "
                       "and calibration only")

    def upload(self, address: int, n: int) -> list[bytes]:
        data = self.read(address, n)
        self.mta = address + n
        step = MAX_CTO - 1
        if n <= step:
            return [positive() + data]
        return [positive() + data[i:i + step] for i in range(0, n, step)]  # slave block mode

    def checksum(self, size: int) -> bytes:
        if size == 0 or size > MAX_CHECKSUM_BLOCK:
            raise XcpError(Err.OUT_OF_RANGE, f"checksum block of {size} bytes",
                           extra=b"\x00\x00" + MAX_CHECKSUM_BLOCK.to_bytes(4, "little"))
        return checksum_response(CHECKSUM_CRC_32, zlib.crc32(self.read(self.mta, size)))

    def download(self, n: int, data: bytes) -> list[bytes]:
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

    def download_next(self, remaining: int, data: bytes) -> list[bytes]:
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
        """The calibration staged since the last call, and none staged from now on."""
        staged, self.staged = self.staged, None
        return staged

    # ------------------------------------------------------------------ pages
    def pages_command(self, cmd: Cmd, p: bytes) -> bytes:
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
