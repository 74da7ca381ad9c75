"""Reads a Meshcat scene back in tests.

pydrake 1.58's Meshcat has no getter for a path's transform (no
GetPackedTransform), so the tests read what Meshcat would send to a browser:
Meshcat.StaticHtml() embeds the current scene tree as base64 msgpack commands
(``set_object``, ``set_transform``, ``set_property``, ``set_animation``), which a
small msgpack decoder below turns back into Python values.
"""

from __future__ import annotations

import base64
import re
import struct

import numpy as np
from pydrake.geometry import Meshcat

# --- a minimal msgpack decoder, enough for Meshcat's messages -----------------


def _unpack(buf: bytes, i: int = 0):
    """Decodes one msgpack value at buf[i:]; returns (value, next index)."""

    def take(n: int) -> bytes:
        nonlocal i
        out = buf[i : i + n]
        i += n
        return out

    def uint(n: int) -> int:
        return int.from_bytes(take(n), "big")

    b = take(1)[0]
    if b <= 0x7F:
        return b, i
    if b >= 0xE0:
        return b - 0x100, i
    if 0x80 <= b <= 0x8F:
        return _unpack_map(buf, i, b & 0x0F)
    if 0x90 <= b <= 0x9F:
        return _unpack_array(buf, i, b & 0x0F)
    if 0xA0 <= b <= 0xBF:
        return take(b & 0x1F).decode(), i
    simple = {0xC0: None, 0xC2: False, 0xC3: True}
    if b in simple:
        return simple[b], i
    if b in (0xC4, 0xC5, 0xC6):
        return take(uint({0xC4: 1, 0xC5: 2, 0xC6: 4}[b])), i
    if b in (0xC7, 0xC8, 0xC9):
        n = uint({0xC7: 1, 0xC8: 2, 0xC9: 4}[b])
        code = take(1)[0]
        return ("ext", code, take(n)), i
    if b == 0xCA:
        return struct.unpack(">f", take(4))[0], i
    if b == 0xCB:
        return struct.unpack(">d", take(8))[0], i
    if b in (0xCC, 0xCD, 0xCE, 0xCF):
        return uint({0xCC: 1, 0xCD: 2, 0xCE: 4, 0xCF: 8}[b]), i
    if b in (0xD0, 0xD1, 0xD2, 0xD3):
        n = {0xD0: 1, 0xD1: 2, 0xD2: 4, 0xD3: 8}[b]
        return int.from_bytes(take(n), "big", signed=True), i
    if b in (0xD4, 0xD5, 0xD6, 0xD7, 0xD8):
        n = {0xD4: 1, 0xD5: 2, 0xD6: 4, 0xD7: 8, 0xD8: 16}[b]
        code = take(1)[0]
        return ("ext", code, take(n)), i
    if b in (0xD9, 0xDA, 0xDB):
        return take(uint({0xD9: 1, 0xDA: 2, 0xDB: 4}[b])).decode(), i
    if b in (0xDC, 0xDD):
        return _unpack_array(buf, i + (2 if b == 0xDC else 4), uint(2 if b == 0xDC else 4))
    if b in (0xDE, 0xDF):
        return _unpack_map(buf, i + (2 if b == 0xDE else 4), uint(2 if b == 0xDE else 4))
    raise ValueError(f"unknown msgpack byte 0x{b:02x} at {i - 1}")


def _unpack_array(buf: bytes, i: int, n: int):
    out = []
    for _ in range(n):
        v, i = _unpack(buf, i)
        out.append(v)
    return out, i


def _unpack_map(buf: bytes, i: int, n: int):
    out = {}
    for _ in range(n):
        k, i = _unpack(buf, i)
        v, i = _unpack(buf, i)
        out[k] = v
    return out, i


def scene_messages(meshcat: Meshcat) -> list[dict]:
    """The decoded commands with which Meshcat's static HTML rebuilds the current scene."""
    html = meshcat.StaticHtml()
    out = []
    for b64 in re.findall(r"data:application/octet-binary;base64,([A-Za-z0-9+/=]+)", html):
        msg, _ = _unpack(base64.b64decode(b64))
        if isinstance(msg, dict) and "type" in msg:
            out.append(msg)
    return out


def packed_transform(meshcat: Meshcat, path: str) -> np.ndarray:
    """The 4x4 transform Meshcat holds for ``path`` (sent column-major), relative to its parent."""
    found = [m for m in scene_messages(meshcat) if m["type"] == "set_transform" and m["path"] == path]
    assert found, f"Meshcat holds no transform for {path}"
    return np.array(found[-1]["matrix"], dtype=float).reshape(4, 4, order="F")


def scene_property(meshcat: Meshcat, path: str, name: str):
    found = [
        m
        for m in scene_messages(meshcat)
        if m["type"] == "set_property" and m["path"] == path and m["property"] == name
    ]
    assert found, f"Meshcat holds no {name!r} property for {path}"
    return found[-1]["value"]
