"""CRC-16/ARC: the checksum of the NDI serial API, also used by our pressure-board protocol.

Polynomial x^16 + x^15 + x^2 + 1 (0x8005, processed reflected as 0xA001), initial value 0, no
final XOR. Check values: CRC(b"123456789") = 0xBB3D, CRC(b"INIT:") = 0xE3A5, CRC(b"OKAY") = 0xA896.
"""

from __future__ import annotations


def _table() -> tuple[int, ...]:
    table = []
    for byte in range(256):
        crc = byte
        for _ in range(8):
            crc = (crc >> 1) ^ 0xA001 if crc & 1 else crc >> 1
        table.append(crc)
    return tuple(table)


_TABLE = _table()


def crc16(data: bytes | str) -> int:
    """CRC-16/ARC of `data` (a str is encoded as latin-1, one byte per character)."""
    if isinstance(data, str):
        data = data.encode("latin-1")
    crc = 0
    for byte in data:
        crc = (crc >> 8) ^ _TABLE[(crc ^ byte) & 0xFF]
    return crc


def crc16_hex(data: bytes | str) -> str:
    """The CRC as the 4 upper-case hex digits both protocols put on the wire."""
    return f"{crc16(data):04X}"
