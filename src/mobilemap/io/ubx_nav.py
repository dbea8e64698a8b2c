"""Fast decoding of fixed-layout UBX messages, built from pyubx2's own payload definitions.

pyubx2 decodes a payload attribute by attribute through Python calls (about 0.2 ms a NAV-PVT),
which made it most of the time of reading a u-blox log. The messages :func:`read_ubx
<mobilemap.io.ubx.read_ubx>` uses have a fixed layout (no repeating group, no variant), so
:class:`FixedLayout` turns pyubx2's definition of each one (``UBX_PAYLOADS_GET``) into one
``struct`` format and a list of bitfields and scales, once, and decodes a payload with a single
``unpack``. pyubx2 stays the source of the message definitions; the values are the ones pyubx2
gives (integers, scaled values rounded like pyubx2's ``SCALROUND``, bitfields split into their
named bits without the reserved ones), which ``tests/test_ubx_nav.py`` checks on every
message of the real captures and on random payloads.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass
from itertools import accumulate
from typing import Any

from pyubx2 import GET, UBX_MSGIDS
from pyubx2.ubxtypes_core import SCALROUND
from pyubx2.ubxtypes_get import UBX_PAYLOADS_GET
from pyubx2.ubxvariants import VARIANTS

__all__ = ["FixedLayout", "NavMessage", "fixed_layout", "frame"]

_INT_CODES = {("U", 1): "B", ("U", 2): "H", ("U", 4): "I", ("U", 8): "Q"}
_INT_CODES.update({("I", 1): "b", ("I", 2): "h", ("I", 4): "i", ("I", 8): "q"})
_INT_CODES.update({("X", 1): "B", ("X", 2): "H", ("X", 4): "I", ("X", 8): "Q"})
_INT_CODES.update({("E", 1): "B", ("E", 2): "H", ("E", 4): "I", ("R", 4): "f", ("R", 8): "d"})


class NavMessage:
    """A decoded message: its pyubx2 identity and attributes (read like a pyubx2 message)."""

    __slots__ = ("__dict__", "identity")

    def __init__(self, identity: str, values: dict[str, Any]) -> None:
        self.identity = identity
        self.__dict__.update(values)


@dataclass(frozen=True)
class _Bits:
    name: str
    shift: int
    mask: int
    scale: float


@dataclass(frozen=True)
class FixedLayout:
    """One message's layout: ``struct`` format, attribute per field, bits per bitfield.

    Attributes
    ----------
    identity : str
        pyubx2's name, e.g. ``"NAV-PVT"``.
    msg_id : bytes
        Class and id bytes.
    size : int
        Payload length (bytes) that the definition describes.
    """

    identity: str
    msg_id: bytes
    size: int
    _struct: struct.Struct
    _fields: tuple[tuple[str | None, float, tuple[_Bits, ...] | None], ...]

    def decode(self, payload: bytes) -> NavMessage:
        """The message of a payload of exactly :attr:`size` bytes.

        Raises
        ------
        ValueError
            A payload of another length.
        """
        if len(payload) != self.size:
            raise ValueError(f"{self.identity}: {len(payload)}-byte payload, expected {self.size}")
        vals: dict[str, Any] = {}
        for raw, (name, scale, bits) in zip(
            self._struct.unpack(payload), self._fields, strict=True
        ):
            if bits is not None:
                for b in bits:
                    v = (raw >> b.shift) & b.mask
                    vals[b.name] = v if b.scale == 1 else round(v * b.scale, SCALROUND)
            elif name is not None:
                vals[name] = raw if scale == 1 else round(raw * scale, SCALROUND)
        return NavMessage(self.identity, vals)

    def encode(self, **values: float) -> bytes:
        """The payload of named values, as ``pyubx2.UBXMessage(..., **values)`` builds it.

        Missing attributes and bits are 0; a scaled value is stored as ``int(value / scale)``.

        Raises
        ------
        struct.error
            A value out of its field's range.
        """
        raws: list[int] = []
        for name, scale, bits in self._fields:
            if bits is not None:
                raw = 0
                for b in bits:
                    v = values.get(b.name, 0)
                    raw |= (int(v / b.scale) if b.scale != 1 else int(v)) << b.shift
                raws.append(raw)
            else:
                v = values.get(name, 0) if name is not None else 0
                raws.append(int(v / scale) if scale != 1 else v)  # type: ignore[arg-type]
        return self._struct.pack(*raws)


def _code(att: str) -> tuple[str, int]:
    kind, size = att[0], int(att[1:])
    code = _INT_CODES.get((kind, size))
    if code is None:
        raise ValueError(f"attribute type {att} has no fixed struct code")
    return code, size


def fixed_layout(identity: str) -> FixedLayout:
    """The :class:`FixedLayout` of a GET message that has one (no group, no variant).

    Raises
    ------
    ValueError
        A message with repeating groups, variants, strings or arrays: decode it with pyubx2.
    """
    ids = {v: k for k, v in UBX_MSGIDS.items()}
    msg_id = ids.get(identity)
    if msg_id is None or msg_id in VARIANTS[GET]:
        raise ValueError(f"{identity}: unknown or has payload variants")
    fmt = ["<"]
    fields: list[tuple[str | None, float, tuple[_Bits, ...] | None]] = []
    size = 0
    for anam, adef in UBX_PAYLOADS_GET[identity].items():
        if anam.endswith("_bit"):
            btyp, bdict = adef
            code, n = _code(btyp)
            bits: list[_Bits] = []
            off = 0
            for key, keyt in bdict.items():
                scale = 1.0
                if isinstance(keyt, tuple):
                    keyt, scale = keyt
                width = int(keyt[1:])
                if not key.startswith("reserved"):
                    bits.append(_Bits(key, off, (1 << width) - 1, scale))
                off += width
            fields.append((None, 1.0, tuple(bits)))
        elif (
            anam.endswith("_group")
            or anam.startswith("_HP")
            or isinstance(adef, tuple)
            and isinstance(adef[1], dict)
        ):
            raise ValueError(f"{identity}: {anam} is a repeating group or a high-precision part")
        else:
            scale = 1.0
            if isinstance(adef, tuple):
                adef, scale = adef
            code, n = _code(adef)
            fields.append((anam, scale, None))
        fmt.append(code)
        size += n
    st = struct.Struct("".join(fmt))
    assert st.size == size
    return FixedLayout(identity, msg_id, size, st, tuple(fields))


def frame(layout: FixedLayout, payload: bytes) -> bytes:
    """The whole UBX frame (sync, class, id, length, payload, checksum) of a payload."""
    body = layout.msg_id + len(payload).to_bytes(2, "little") + payload
    return b"\xb5\x62" + body + bytes((sum(body) & 0xFF, sum(accumulate(body)) & 0xFF))
