"""The fast fixed-layout decoder gives exactly pyubx2's values (io/ubx_nav.py)."""

from __future__ import annotations

import random
from typing import Any

import pytest
from pyubx2 import GET, UBX_MSGIDS, UBXReader

from mobilemap.io.ubx import _NAV_LENGTHS, scan_frames, ubx_checksum, ubx_name
from mobilemap.io.ubx_nav import fixed_layout, frame
from realdata import REAL

LAYOUTS = {name: fixed_layout(name) for name in _NAV_LENGTHS}
IDS = {v: k for k, v in UBX_MSGIDS.items()}


def _pyubx2(raw: bytes) -> dict[str, Any]:
    return {k: v for k, v in vars(UBXReader.parse(raw, msgmode=GET)).items() if k[0] != "_"}


def _frame(name: str, payload: bytes) -> bytes:
    body = IDS[name] + len(payload).to_bytes(2, "little") + payload
    return b"\xb5\x62" + body + ubx_checksum(body)


def test_sizes_are_the_payload_lengths_the_reader_accepts() -> None:
    for name, lay in LAYOUTS.items():
        assert lay.size in _NAV_LENGTHS[name]
        assert lay.size == max(_NAV_LENGTHS[name])


@pytest.mark.parametrize("name", sorted(LAYOUTS))
def test_random_payloads_decode_as_pyubx2(name: str) -> None:
    rng = random.Random(f"ubx-nav-{name}")
    lay = LAYOUTS[name]
    for _ in range(400):
        payload = rng.randbytes(lay.size)
        got = vars(lay.decode(payload))
        assert got == _pyubx2(_frame(name, payload))
    # the sign of signed fields and the scaled ones (lat, lon 1e-7 deg) pinned on extremes
    for fill in (b"\x00", b"\xff", b"\x80", b"\x7f"):
        payload = fill * lay.size
        assert vars(lay.decode(payload)) == _pyubx2(_frame(name, payload))


@pytest.mark.skipif(not (REAL / "ublox-pyubx2").is_dir(), reason="realdata not available")
def test_real_captures_decode_as_pyubx2() -> None:
    n = 0
    for path in sorted((REAL / "ublox-pyubx2").iterdir()):
        for fr in scan_frames(path.read_bytes()):
            name = ubx_name(fr.raw) if fr.kind == "ubx" else ""
            if name in LAYOUTS and len(fr.raw) - 8 == LAYOUTS[name].size:
                assert vars(LAYOUTS[name].decode(fr.raw[6:-2])) == _pyubx2(fr.raw), path.name
                n += 1
    assert n > 100


def test_other_lengths_and_layouts_are_refused() -> None:
    lay = LAYOUTS["NAV-PVT"]
    with pytest.raises(ValueError, match="84-byte payload, expected 92"):
        lay.decode(bytes(84))
    with pytest.raises(ValueError):
        fixed_layout("NAV-SAT")  # a repeating group: pyubx2 decodes it


def test_checksum_closed_form_matches_running_sums() -> None:
    rng = random.Random(3)
    for _ in range(200):
        body = rng.randbytes(rng.randrange(0, 300))
        a = b = 0
        for x in body:
            a = (a + x) & 0xFF
            b = (b + a) & 0xFF
        assert ubx_checksum(body) == bytes((a, b))


@pytest.mark.parametrize("name", sorted(LAYOUTS))
def test_encode_builds_pyubx2s_bytes(name: str) -> None:
    from pyubx2 import UBXMessage

    rng = random.Random(f"ubx-enc-{name}")
    lay = LAYOUTS[name]
    for _ in range(200):
        # random raw payloads decoded give every attribute a valid value, scaled ones included
        vals = vars(lay.decode(rng.randbytes(lay.size)))
        if rng.random() < 0.3:  # some attributes left out: 0 in both
            # (the first always kept: pyubx2 builds no payload at all from no keyword)
            vals = {k: v for i, (k, v) in enumerate(vals.items()) if i == 0 or rng.random() < 0.5}
        want = bytes(UBXMessage("NAV", name, GET, **vals).serialize())
        assert frame(lay, lay.encode(**vals)) == want
