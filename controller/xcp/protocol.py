"""XCP packet layouts and codes (ASAM MCD-1 XCP 1.x, CAN transport, Intel byte order).

Pure: bytes in, values out and back.  A CTO on CAN is at most 8 bytes (MAX_CTO = MAX_DTO =
8), address granularity BYTE, so UPLOAD carries at most 7 data bytes a response and DOWNLOAD
6 a command (more in block mode: the slave's UPLOAD answers in several packets, the master's
DOWNLOAD continues with DOWNLOAD_NEXT).
"""

from __future__ import annotations

import struct
from enum import IntEnum
from typing import NamedTuple

MAX_CTO = 8
MAX_DTO = 8
PROTOCOL_VERSION = 1  # XCP protocol layer version, most significant byte
TRANSPORT_VERSION = 1  # XCP on CAN transport layer version, most significant byte
MAX_BS = 32  # master block mode: DOWNLOAD + up to 31 DOWNLOAD_NEXT (<= 188 bytes)
MIN_ST = 0  # no separation time needed between block frames [100 us]
QUEUE_SIZE = 0  # no interleaved mode
DRIVER_VERSION = 0x10  # this slave's driver version, 1.0

PID_RES = 0xFF
PID_ERR = 0xFE
PID_EV = 0xFD
PID_SERV = 0xFC


class Cmd(IntEnum):
    CONNECT = 0xFF
    DISCONNECT = 0xFE
    GET_STATUS = 0xFD
    SYNCH = 0xFC
    GET_COMM_MODE_INFO = 0xFB
    GET_ID = 0xFA
    SET_REQUEST = 0xF9
    GET_SEED = 0xF8
    UNLOCK = 0xF7
    SET_MTA = 0xF6
    UPLOAD = 0xF5
    SHORT_UPLOAD = 0xF4
    BUILD_CHECKSUM = 0xF3
    TRANSPORT_LAYER_CMD = 0xF2
    USER_CMD = 0xF1
    DOWNLOAD = 0xF0
    DOWNLOAD_NEXT = 0xEF
    DOWNLOAD_MAX = 0xEE
    SHORT_DOWNLOAD = 0xED
    MODIFY_BITS = 0xEC
    SET_CAL_PAGE = 0xEB
    GET_CAL_PAGE = 0xEA
    GET_PAG_PROCESSOR_INFO = 0xE9
    GET_SEGMENT_INFO = 0xE8
    GET_PAGE_INFO = 0xE7
    SET_SEGMENT_MODE = 0xE6
    GET_SEGMENT_MODE = 0xE5
    COPY_CAL_PAGE = 0xE4
    CLEAR_DAQ_LIST = 0xE3
    SET_DAQ_PTR = 0xE2
    WRITE_DAQ = 0xE1
    SET_DAQ_LIST_MODE = 0xE0
    GET_DAQ_LIST_MODE = 0xDF
    START_STOP_DAQ_LIST = 0xDE
    START_STOP_SYNCH = 0xDD
    GET_DAQ_CLOCK = 0xDC
    READ_DAQ = 0xDB
    GET_DAQ_PROCESSOR_INFO = 0xDA
    GET_DAQ_RESOLUTION_INFO = 0xD9
    GET_DAQ_LIST_INFO = 0xD8
    GET_DAQ_EVENT_INFO = 0xD7
    FREE_DAQ = 0xD6
    ALLOC_DAQ = 0xD5
    ALLOC_ODT = 0xD4
    ALLOC_ODT_ENTRY = 0xD3


class Err(IntEnum):
    CMD_SYNCH = 0x00
    CMD_BUSY = 0x10
    DAQ_ACTIVE = 0x11
    PGM_ACTIVE = 0x12
    CMD_UNKNOWN = 0x20
    CMD_SYNTAX = 0x21
    OUT_OF_RANGE = 0x22
    WRITE_PROTECTED = 0x23
    ACCESS_DENIED = 0x24
    ACCESS_LOCKED = 0x25
    PAGE_NOT_VALID = 0x26
    MODE_NOT_VALID = 0x27
    SEGMENT_NOT_VALID = 0x28
    SEQUENCE = 0x29
    DAQ_CONFIG = 0x2A
    MEMORY_OVERFLOW = 0x30
    GENERIC = 0x31
    VERIFY = 0x32
    RESOURCE_TEMPORARY_NOT_ACCESSIBLE = 0x33


class Resource(IntEnum):
    CAL_PAG = 0x01
    DAQ = 0x04
    STIM = 0x08
    PGM = 0x10


# COMM_MODE_BASIC: Intel byte order, byte granularity, slave block mode, optional info
COMM_MODE_BASIC = 0x40 | 0x80
COMM_MODE_OPTIONAL = 0x01  # master block mode
SESSION_DAQ_RUNNING = 0x40

CHECKSUM_CRC_32 = 0x09
GET_ID_ASCII = 0
GET_ID_A2L_NAME = 1
GET_ID_A2L_FILE = 4

# SET_CAL_PAGE / GET_CAL_PAGE mode bits
PAGE_ECU = 0x01
PAGE_XCP = 0x02
PAGE_ALL = 0x80

# SET_DAQ_LIST_MODE mode bits; GET_DAQ_CLOCK and DAQ timestamps
DAQ_MODE_SELECTED = 0x01  # in the DAQ list mode byte: selected for START_STOP_SYNCH
DAQ_MODE_DIRECTION_STIM = 0x02
DAQ_MODE_TIMESTAMP = 0x10
DAQ_MODE_PID_OFF = 0x20
DAQ_MODE_RUNNING = 0x40
DAQ_STOP, DAQ_START, DAQ_SELECT = 0, 1, 2
SYNCH_STOP_ALL, SYNCH_START_SELECTED, SYNCH_STOP_SELECTED = 0, 1, 2

U16 = struct.Struct("<H")
U32 = struct.Struct("<I")


class XcpError(Exception):
    """A command refused: becomes the ERR packet [0xFE, code, *extra]."""

    def __init__(self, code: Err, why: str, extra: bytes = b"") -> None:
        super().__init__(f"{code.name}: {why}")
        self.code = code
        self.why = why
        self.extra = extra


def error_packet(code: int, extra: bytes = b"") -> bytes:
    return bytes((PID_ERR, code)) + extra


def positive(*payload: int) -> bytes:
    return bytes((PID_RES, *payload))


class Address(NamedTuple):
    extension: int
    address: int


def u32(data: bytes | bytearray | memoryview, offset: int) -> int:
    return int(U32.unpack_from(data, offset)[0])


def u16(data: bytes | bytearray | memoryview, offset: int) -> int:
    return int(U16.unpack_from(data, offset)[0])


def need(data: bytes | bytearray | memoryview, length: int, cmd: Cmd) -> None:
    """A command shorter than its layout is a syntax error, not an index error."""
    if len(data) < length:
        raise XcpError(Err.CMD_SYNTAX, f"{cmd.name} needs {length} bytes, got {len(data)}")


def connect_response(resource: int) -> bytes:
    return bytes((PID_RES, resource, COMM_MODE_BASIC, MAX_CTO)) + U16.pack(MAX_DTO) \
        + bytes((PROTOCOL_VERSION, TRANSPORT_VERSION))


def status_response(session: int, protection: int, config_id: int = 0) -> bytes:
    return bytes((PID_RES, session, protection, 0)) + U16.pack(config_id)


def comm_mode_info_response() -> bytes:
    return bytes((PID_RES, 0, COMM_MODE_OPTIONAL, 0, MAX_BS, MIN_ST, QUEUE_SIZE,
                  DRIVER_VERSION))


def get_id_response(length: int, inline: bytes | None = None) -> bytes:
    """Mode 0: the identification is uploaded from the MTA (set to it); mode 1: it follows
    in this packet (only when it fits)."""
    if inline is not None:
        return bytes((PID_RES, 1, 0, 0)) + U32.pack(length) + inline
    return bytes((PID_RES, 0, 0, 0)) + U32.pack(length)


def checksum_response(kind: int, value: int) -> bytes:
    return bytes((PID_RES, kind, 0, 0)) + U32.pack(value & 0xFFFFFFFF)


def daq_clock_response(timestamp: int) -> bytes:
    return bytes((PID_RES, 0, 0, 0)) + U32.pack(timestamp & 0xFFFFFFFF)
