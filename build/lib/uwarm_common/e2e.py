"""CRC-8 SAE J1850 (poly 0x1D, init 0xFF, xor-out 0xFF), as AUTOSAR's Crc_CalculateCRC8.

E2E profile 1 style: the CRC runs over the 16-bit data ID (low byte first) and then the
payload bytes after the CRC byte, so a frame that lands on the wrong ID fails its check.
"""

from __future__ import annotations

from functools import cache

POLY = 0x1D
INIT = 0xFF
XOR_OUT = 0xFF


@cache
def crc8_table() -> tuple[int, ...]:
    table = []
    for byte in range(256):
        crc = byte
        for _ in range(8):
            crc = ((crc << 1) ^ POLY) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
        table.append(crc)
    return tuple(table)


def crc8_after(data: bytes, start: int = INIT) -> int:
    """The running (un-XORed) CRC register after ``data``."""
    table = crc8_table()
    crc = start
    for byte in data:
        crc = table[crc ^ byte]
    return crc


def crc8(data: bytes) -> int:
    """The finished CRC-8/SAE-J1850 of ``data`` (check value of b"123456789" is 0x4B)."""
    return crc8_after(data) ^ XOR_OUT


def e2e_crc(data_id: int, payload_after_crc: bytes) -> int:
    return crc8(data_id.to_bytes(2, "little") + payload_after_crc)
