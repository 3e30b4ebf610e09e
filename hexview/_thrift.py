"""A minimal Thrift compact-protocol codec, enough to re-address Parquet footers.

The Parquet footer (``FileMetaData``) is a Thrift struct in the compact protocol. The crash-safe
Parquet writer (:mod:`hexview._parquet`) writes every row group as a standalone one-group file
in memory, moves its column chunks into the recording and must shift the byte offsets in that
group's metadata; pyarrow exposes footers read-only, hence this codec. It decodes a struct into
a generic tree (field id, compact type, value) and encodes such a tree back byte for byte, so
fields it does not know about pass through unchanged.
"""

from __future__ import annotations

import struct
from typing import Any

# compact type codes
BOOL_TRUE, BOOL_FALSE, BYTE, I16, I32, I64, DOUBLE, BINARY, LIST, SET, MAP, STRUCT = range(1, 13)

#: A struct: its fields in file order, each ``[field_id, compact_type, value]``.
Struct = list


def _read_varint(buf: bytes, pos: int) -> tuple[int, int]:
    shift = result = 0
    while True:
        b = buf[pos]
        pos += 1
        result |= (b & 0x7F) << shift
        if not b & 0x80:
            return result, pos
        shift += 7


def _unzig(n: int) -> int:
    return (n >> 1) ^ -(n & 1)


def _value(buf: bytes, pos: int, ctype: int) -> tuple[Any, int]:
    if ctype in (BOOL_TRUE, BOOL_FALSE):  # inside a list: one byte, 1 = true
        return buf[pos] == BOOL_TRUE, pos + 1
    if ctype == BYTE:
        return struct.unpack_from("b", buf, pos)[0], pos + 1
    if ctype in (I16, I32, I64):
        n, pos = _read_varint(buf, pos)
        return _unzig(n), pos
    if ctype == DOUBLE:
        return struct.unpack_from("<d", buf, pos)[0], pos + 8
    if ctype == BINARY:
        n, pos = _read_varint(buf, pos)
        return bytes(buf[pos:pos + n]), pos + n
    if ctype in (LIST, SET):
        head = buf[pos]
        pos += 1
        size, etype = head >> 4, head & 0x0F
        if size == 15:
            size, pos = _read_varint(buf, pos)
        items = []
        for _ in range(size):
            v, pos = _value(buf, pos, etype)
            items.append(v)
        return (etype, items), pos
    if ctype == MAP:
        size, pos = _read_varint(buf, pos)
        if size == 0:
            return (0, 0, []), pos
        kv = buf[pos]
        pos += 1
        pairs = []
        for _ in range(size):
            k, pos = _value(buf, pos, kv >> 4)
            v, pos = _value(buf, pos, kv & 0x0F)
            pairs.append((k, v))
        return (kv >> 4, kv & 0x0F, pairs), pos
    if ctype == STRUCT:
        return decode_struct(buf, pos)
    raise ValueError(f"thrift: unknown compact type {ctype} at byte {pos}")


def decode_struct(buf: bytes, pos: int = 0) -> tuple[Struct, int]:
    """Decode one struct starting at ``pos``; returns (fields, position after it)."""
    fields: Struct = []
    last = 0
    while True:
        head = buf[pos]
        pos += 1
        if head == 0:
            return fields, pos
        delta, ctype = head >> 4, head & 0x0F
        if delta:
            fid = last + delta
        else:
            n, pos = _read_varint(buf, pos)
            fid = _unzig(n)
        if ctype in (BOOL_TRUE, BOOL_FALSE):
            value: Any = ctype == BOOL_TRUE
        else:
            value, pos = _value(buf, pos, ctype)
        fields.append([fid, ctype, value])
        last = fid


def _varint(n: int) -> bytes:
    out = bytearray()
    while True:
        b = n & 0x7F
        n >>= 7
        if n:
            out.append(b | 0x80)
        else:
            out.append(b)
            return bytes(out)


def _zig(n: int) -> int:
    return (n << 1) ^ (n >> 63)


def _encode_value(ctype: int, value: Any, out: bytearray) -> None:
    if ctype in (BOOL_TRUE, BOOL_FALSE):
        out.append(BOOL_TRUE if value else BOOL_FALSE)
    elif ctype == BYTE:
        out += struct.pack("b", value)
    elif ctype in (I16, I32, I64):
        out += _varint(_zig(value))
    elif ctype == DOUBLE:
        out += struct.pack("<d", value)
    elif ctype == BINARY:
        out += _varint(len(value)) + value
    elif ctype in (LIST, SET):
        etype, items = value
        if len(items) < 15:
            out.append((len(items) << 4) | etype)
        else:
            out.append(0xF0 | etype)
            out += _varint(len(items))
        for v in items:
            if isinstance(v, bytes | bytearray) and etype == STRUCT:
                out += v  # an already encoded struct
            else:
                _encode_value(etype, v, out)
    elif ctype == MAP:
        ktype, vtype, pairs = value
        out += _varint(len(pairs))
        if pairs:
            out.append((ktype << 4) | vtype)
            for k, v in pairs:
                _encode_value(ktype, k, out)
                _encode_value(vtype, v, out)
    elif ctype == STRUCT:
        out += encode_struct(value)
    else:
        raise ValueError(f"thrift: unknown compact type {ctype}")


def encode_struct(fields: Struct) -> bytes:
    """Encode a struct tree (as :func:`decode_struct` returns it)."""
    out = bytearray()
    last = 0
    for fid, ctype, value in fields:
        if ctype in (BOOL_TRUE, BOOL_FALSE):
            ctype = BOOL_TRUE if value else BOOL_FALSE
        delta = fid - last
        if 0 < delta <= 15:
            out.append((delta << 4) | ctype)
        else:
            out.append(ctype)
            out += _varint(_zig(fid))
        if ctype not in (BOOL_TRUE, BOOL_FALSE):
            _encode_value(ctype, value, out)
        last = fid
    out.append(0)
    return bytes(out)


def field(fields: Struct, fid: int) -> list | None:
    """The ``[fid, type, value]`` entry of a struct, or None."""
    for f in fields:
        if f[0] == fid:
            return f
    return None
