"""A minimal XCP master for the tests, written from the standard's byte layouts (ASAM MCD-1
XCP 1.x, CAN, Intel byte order), not from the slave's code: every code and layout here is
transcribed independently, so a slave that got one wrong fails against it."""

from __future__ import annotations

import struct
from collections.abc import Callable

# command codes (master -> slave)
CONNECT, DISCONNECT, GET_STATUS, SYNCH, GET_COMM_MODE_INFO, GET_ID = (
    0xFF, 0xFE, 0xFD, 0xFC, 0xFB, 0xFA)
GET_SEED, UNLOCK, SET_MTA, UPLOAD, SHORT_UPLOAD, BUILD_CHECKSUM = (
    0xF8, 0xF7, 0xF6, 0xF5, 0xF4, 0xF3)
DOWNLOAD, DOWNLOAD_NEXT, SHORT_DOWNLOAD = 0xF0, 0xEF, 0xED
SET_CAL_PAGE, GET_CAL_PAGE, COPY_CAL_PAGE = 0xEB, 0xEA, 0xE4
SET_DAQ_PTR, WRITE_DAQ, SET_DAQ_LIST_MODE, START_STOP_DAQ_LIST, START_STOP_SYNCH = (
    0xE2, 0xE1, 0xE0, 0xDE, 0xDD)
GET_DAQ_CLOCK, FREE_DAQ, ALLOC_DAQ, ALLOC_ODT, ALLOC_ODT_ENTRY = 0xDC, 0xD6, 0xD5, 0xD4, 0xD3
GET_DAQ_RESOLUTION_INFO = 0xD9
# packet identifiers and error codes (slave -> master)
RES, ERR = 0xFF, 0xFE
ERR_CMD_SYNCH, ERR_CMD_UNKNOWN, ERR_CMD_SYNTAX, ERR_OUT_OF_RANGE = 0x00, 0x20, 0x21, 0x22
ERR_WRITE_PROTECTED, ERR_ACCESS_DENIED, ERR_ACCESS_LOCKED = 0x23, 0x24, 0x25
ERR_PAGE_NOT_VALID, ERR_MODE_NOT_VALID, ERR_SEGMENT_NOT_VALID = 0x26, 0x27, 0x28
ERR_SEQUENCE, ERR_DAQ_CONFIG, ERR_MEMORY_OVERFLOW = 0x29, 0x2A, 0x30
RESOURCE_CAL_PAG, RESOURCE_DAQ = 0x01, 0x04


class Refused(Exception):
    def __init__(self, code: int) -> None:
        super().__init__(f"XCP error 0x{code:02X}")
        self.code = code


def set_mta(address: int, extension: int = 0) -> bytes:
    return bytes((SET_MTA, 0, 0, extension)) + struct.pack("<I", address)


def short_upload(n: int, address: int, extension: int = 0) -> bytes:
    return bytes((SHORT_UPLOAD, n, 0, extension)) + struct.pack("<I", address)


def download(total: int, data: bytes) -> bytes:
    return bytes((DOWNLOAD, total)) + data


def download_next(remaining: int, data: bytes) -> bytes:
    return bytes((DOWNLOAD_NEXT, remaining)) + data


def write_daq(size: int, address: int) -> bytes:
    return bytes((WRITE_DAQ, 0xFF, size, 0)) + struct.pack("<I", address)


class Master:
    """Over ``transact(packet) -> responses`` (in process, or a CAN link in a test)."""

    def __init__(self, transact: Callable[[bytes], list[bytes]]) -> None:
        self.transact = transact

    def ask(self, packet: bytes) -> bytes:
        responses = self.transact(packet)
        assert len(responses) == 1, responses
        r = responses[0]
        if r[0] == ERR:
            raise Refused(r[1])
        assert r[0] == RES, r.hex()
        return r

    def connect(self) -> dict[str, int]:
        r = self.ask(bytes((CONNECT, 0)))
        return {"resource": r[1], "comm_mode_basic": r[2], "max_cto": r[3],
                "max_dto": struct.unpack_from("<H", r, 4)[0], "protocol": r[6],
                "transport": r[7]}

    def protection(self) -> int:
        return self.ask(bytes((GET_STATUS,)))[2]

    def unlock(self, resource: int, key_of: Callable[[int, bytes], bytes]) -> int:
        r = self.ask(bytes((GET_SEED, 0, resource)))
        seed = bytes(r[2:2 + r[1]])
        key = key_of(resource, seed)
        return self.ask(bytes((UNLOCK, len(key))) + key)[1]

    def upload(self, address: int, n: int) -> bytes:
        self.ask(set_mta(address))
        out = b""
        for r in self.transact(bytes((UPLOAD, n))):
            if r[0] == ERR:
                raise Refused(r[1])
            out += r[1:]
        return out[:n]

    def short_upload(self, address: int, n: int) -> bytes:
        return self.ask(short_upload(n, address))[1:1 + n]

    def download(self, address: int, data: bytes) -> None:
        """One transfer: DOWNLOAD, and DOWNLOAD_NEXT packets when it exceeds 6 bytes."""
        self.ask(set_mta(address))
        packets = [download(len(data), data[:6])]
        at = 6
        while at < len(data):
            packets.append(download_next(len(data) - at, data[at:at + 6]))
            at += 6
        for p in packets[:-1]:
            assert self.transact(p) == []  # block mode: silent until the last packet
        self.ask(packets[-1])

    def get_id(self, kind: int) -> bytes:
        r = self.ask(bytes((GET_ID, kind)))
        length = struct.unpack_from("<I", r, 4)[0]
        out = b""
        while len(out) < length:  # mode 0: upload from the MTA the slave set
            for p in self.transact(bytes((UPLOAD, min(7, length - len(out))))):
                out += p[1:]
        return out[:length]
