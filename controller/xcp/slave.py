"""The XCP command processor: one command packet in, its response packets out.

No I/O and no clock of its own: the caller passes ``now_us`` and sends what comes back.
Here: the session (connected, else silence, as the standard says), seed & key, CAL/PAG
unlocked (ERR_ACCESS_LOCKED), identification; the memory side (reads, writes staged for the
cycle boundary, pages) is ``controller.xcp.access``.  Each refusal keeps its reason in
``last_refusal``.

Seed & key: a 6-byte random seed per GET_SEED; the key is the first 6 bytes of
AES-CMAC(operator key, "uwarm-xcp-unlock" | resource | seed).  A wrong key disconnects (the
standard's rule), so every guess costs a new CONNECT and a new seed.
"""

from __future__ import annotations

from collections.abc import Callable

from controller.config import ControllerConfig
from controller.xcp.access import SlaveMemory, Staged
from controller.xcp.daq import EVENT_NAMES, EVENT_PERIODS_MS, DaqProcessor
from controller.xcp.memory import (
    ID_BASE,
)
from controller.xcp.protocol import (
    GET_ID_A2L_FILE,
    GET_ID_A2L_NAME,
    GET_ID_ASCII,
    MAX_CTO,
    SESSION_DAQ_RUNNING,
    Cmd,
    Err,
    Resource,
    XcpError,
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
DAQ_COMMANDS = frozenset({Cmd.FREE_DAQ, Cmd.ALLOC_DAQ, Cmd.ALLOC_ODT, Cmd.ALLOC_ODT_ENTRY,
                          Cmd.SET_DAQ_PTR, Cmd.WRITE_DAQ, Cmd.SET_DAQ_LIST_MODE,
                          Cmd.GET_DAQ_LIST_MODE, Cmd.START_STOP_DAQ_LIST,
                          Cmd.START_STOP_SYNCH, Cmd.GET_DAQ_PROCESSOR_INFO,
                          Cmd.GET_DAQ_RESOLUTION_INFO})


def unlock_key(operator_key: bytes, resource: int, seed: bytes) -> bytes:
    """The key a master must send for ``seed`` (what a seed-and-key function computes)."""
    return cmac(operator_key, KEY_LABEL + bytes((resource,)) + seed)[:KEY_BYTES]


class XcpSlave:
    def __init__(self, cfg: ControllerConfig, *, key: bytes | None, a2l: bytes,
                 a2l_name: str, active: Callable[[], bool], refresh: Callable[[], None],
                 seed: Callable[[int], bytes], bus_bits_per_s: float = 0.0,
                 budget_bits_per_s: float = 500_000.0, ident: str = "uwarm-hil") -> None:
        """``active``: the controller is ACTIVE now; ``refresh``: fill the measurement block
        (before it is read); ``seed``: n random bytes."""
        self.mem = SlaveMemory(cfg, active, refresh)
        self.pages = self.mem.pages
        self.measurements = self.mem.measurements
        self.key = key
        self.a2l = a2l
        self.ident = {GET_ID_ASCII: ident.encode(), GET_ID_A2L_NAME: a2l_name.encode(),
                      GET_ID_A2L_FILE: a2l}
        self.seed_source = seed
        self.daq = DaqProcessor(self.mem.resolve_daq, cfg.rate_hz, bus_bits_per_s,
                                budget_bits_per_s)
        self.connected = False
        self.locked = int(Resource.CAL_PAG)  # protected resources, still locked
        self.seed: bytes | None = None
        self.seed_resource = 0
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
        if self.mem.block is not None and cmd != Cmd.DOWNLOAD_NEXT:
            self.mem.block = None  # an interrupted block is dropped, never written in part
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
        self.mem.block = None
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
            self.mem.mta = u32(p, 4)
            return [positive()]
        if cmd == Cmd.UPLOAD:
            need(p, 2, cmd)
            return self.mem.upload(self.mem.mta, p[1])
        if cmd == Cmd.SHORT_UPLOAD:
            need(p, 8, cmd)
            if p[1] > MAX_CTO - 1:
                raise XcpError(Err.OUT_OF_RANGE, f"SHORT_UPLOAD of {p[1]} bytes: at most "
                               f"{MAX_CTO - 1}")
            return self.mem.upload(u32(p, 4), p[1])
        if cmd == Cmd.BUILD_CHECKSUM:
            need(p, 8, cmd)
            return [self.mem.checksum(u32(p, 4))]
        if cmd == Cmd.DOWNLOAD:
            self._require_cal()
            need(p, 2, cmd)
            return self.mem.download(p[1], p[2:])
        if cmd == Cmd.DOWNLOAD_NEXT:
            need(p, 2, cmd)
            return self.mem.download_next(p[1], p[2:])
        if cmd == Cmd.SHORT_DOWNLOAD:
            self._require_cal()
            need(p, 8, cmd)
            if p[1] > MAX_CTO - 8:
                raise XcpError(Err.OUT_OF_RANGE, f"SHORT_DOWNLOAD of {p[1]} bytes: at most "
                               f"{MAX_CTO - 8} on CAN (use SET_MTA + DOWNLOAD)")
            return [positive()]
        if cmd in (Cmd.SET_CAL_PAGE, Cmd.GET_CAL_PAGE, Cmd.COPY_CAL_PAGE):
            self._require_cal()
            return [self.mem.pages_command(cmd, p)]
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
        self.mem.id_area, self.mem.mta = text, ID_BASE
        return get_id_response(len(text))

    def _event_info(self, channel: int) -> bytes:
        if channel >= len(EVENT_NAMES):
            raise XcpError(Err.OUT_OF_RANGE, f"event channel {channel}")
        name = EVENT_NAMES[channel].encode()
        self.mem.id_area, self.mem.mta = name, ID_BASE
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

    def take_staged(self) -> Staged | None:
        """The calibration staged since the last call (None: nothing changed)."""
        return self.mem.take_staged()
