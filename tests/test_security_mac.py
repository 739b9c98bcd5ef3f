"""The keyed MAC trailer (SPEC.md 4.2): sealing, verifying, rotation, tampering, garbage."""

from __future__ import annotations

import hashlib
import hmac

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hrc.errors import DecodeError
from hrc.wire import (
    CRC32,
    ControlDatagram,
    FrameDatagram,
    MacTrailer,
    Ping,
    Subscribe,
    decode_control,
    decode_datagram,
    decode_frame,
    encode_control,
    encode_frame,
)
from hrc.wire.constants import FRAME_SIZE, TrailerKind

K1 = bytes(range(32))
K2 = bytes(range(32, 64))
MAC1 = MacTrailer({1: K1}, 1)
MAC2 = MacTrailer({2: K2}, 2)
ROTATING = MacTrailer({1: K1, 2: K2}, 2)

FRAME = FrameDatagram(
    session_id=0x1234ABCD,
    seq=42,
    t_send_ns=10,
    t_glove_ns=9,
    t_mocap_ns=8,
    mocap_frame=7,
    glove_counter=6,
    pressures=(1, 2, 3, 4, 5),
)


def test_trailer_layout_is_key_id_then_truncated_hmac_sha256() -> None:
    data = encode_frame(FRAME, MAC1)
    assert len(data) == FRAME_SIZE
    assert data[5] == TrailerKind.MAC
    body, trailer = data[:116], data[116:]
    assert trailer[0] == 1
    want = hmac.new(K1, body + b"\x01", hashlib.sha256).digest()[:7]
    assert trailer[1:] == want
    assert decode_frame(data, MAC1) == FRAME


def test_control_round_trip_and_size() -> None:
    d = ControlDatagram(5, 9, Subscribe(lease_ms=2000, name="r"))
    data = encode_control(d, MAC1)
    assert len(data) == len(encode_control(d))  # same size as the CRC-32 datagram
    assert decode_control(data, MAC1) == d


def test_another_key_with_the_same_id_is_rejected() -> None:
    other = MacTrailer({1: K2}, 1)
    with pytest.raises(DecodeError) as e:
        decode_frame(encode_frame(FRAME, other), MAC1)
    assert e.value.reason == "bad_trailer"


def test_an_unknown_key_id_is_its_own_reason() -> None:
    with pytest.raises(DecodeError) as e:
        decode_frame(encode_frame(FRAME, MAC2), MAC1)
    assert e.value.reason == "unknown_key"


def test_crc_and_mac_receivers_reject_each_other() -> None:
    with pytest.raises(DecodeError) as e:
        decode_frame(encode_frame(FRAME), MAC1)
    assert e.value.reason == "bad_trailer_kind"
    with pytest.raises(DecodeError) as e:
        decode_frame(encode_frame(FRAME, MAC1), CRC32)
    assert e.value.reason == "bad_trailer_kind"


def test_rotation_accepts_current_and_previous_and_sends_current() -> None:
    assert decode_frame(encode_frame(FRAME, MAC1), ROTATING) == FRAME
    assert decode_frame(encode_frame(FRAME, MAC2), ROTATING) == FRAME
    assert encode_frame(FRAME, ROTATING)[116] == 2
    # A receiver that only has the old key does not take the new one.
    with pytest.raises(DecodeError):
        decode_frame(encode_frame(FRAME, ROTATING), MAC1)


def test_key_id_cannot_be_swapped_onto_another_keys_tag() -> None:
    # Same secret under two ids: the id is in the MAC input, so relabelling fails.
    two = MacTrailer({1: K1, 3: K1}, 1)
    data = bytearray(encode_frame(FRAME, two))
    data[116] = 3
    with pytest.raises(DecodeError) as e:
        decode_frame(bytes(data), two)
    assert e.value.reason == "bad_trailer"


def test_bad_construction_is_refused() -> None:
    with pytest.raises(ValueError, match="at least one key"):
        MacTrailer({}, 1)
    with pytest.raises(ValueError, match="32"):
        MacTrailer({1: b"short"}, 1)
    with pytest.raises(ValueError, match=r"0\.\.255"):
        MacTrailer({256: K1}, 256)
    with pytest.raises(ValueError, match="send key id"):
        MacTrailer({1: K1}, 2)
    assert "00010203" not in repr(MAC1) and K1.hex() not in repr(ROTATING)


@settings(max_examples=300, deadline=None)
@given(pos=st.integers(0, FRAME_SIZE - 1), bit=st.integers(0, 7))
def test_every_single_bit_flip_of_a_frame_is_rejected(pos: int, bit: int) -> None:
    data = bytearray(encode_frame(FRAME, MAC1))
    data[pos] ^= 1 << bit
    with pytest.raises(DecodeError):
        decode_frame(bytes(data), MAC1)


@settings(max_examples=200, deadline=None)
@given(
    seq=st.integers(0, 2**32 - 1),
    pid=st.integers(0, 2**64 - 1),
    pos=st.integers(0, 10_000),
    xor=st.integers(1, 255),
)
def test_tampered_control_bytes_are_always_rejected(seq: int, pid: int, pos: int, xor: int) -> None:
    data = bytearray(encode_control(ControlDatagram(7, seq, Ping(id=pid, t1_ns=1)), MAC1))
    assert decode_datagram(bytes(data), MAC1).seq == seq
    data[pos % len(data)] ^= xor
    with pytest.raises(DecodeError):
        decode_datagram(bytes(data), MAC1)


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=1200))
def test_garbage_raises_decode_error_only(data: bytes) -> None:
    with pytest.raises(DecodeError):
        decode_datagram(data, ROTATING)


@settings(max_examples=100, deadline=None)
@given(st.binary(min_size=FRAME_SIZE, max_size=FRAME_SIZE))
def test_random_frames_with_the_mac_kind_never_verify(data: bytes) -> None:
    forged = bytearray(data)
    forged[0:6] = b"HR\x01\x01\x00\x01"
    forged[116] = 1
    with pytest.raises(DecodeError):
        decode_frame(bytes(forged), MAC1)


def test_trailer_split_and_byte_by_byte_prefixes_never_decode() -> None:
    data = encode_frame(FRAME, MAC1)
    for n in range(len(data)):
        with pytest.raises(DecodeError):
            decode_datagram(data[:n], MAC1)
    assert decode_datagram(data, MAC1) == FRAME
