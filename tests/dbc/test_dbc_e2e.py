"""E2E Profile 1 pure functions and check state, against independent references.

File names carry a ``dbc_`` prefix because pytest imports test modules by
basename (rootdir mode) and other packages have e2e/report/vcan tests too.
"""

from __future__ import annotations

import random

import e2e.crc
import e2e.p01
import pytest

from dbc.e2e import (
    CRC8_TABLE,
    P01CheckState,
    P01Status,
    check_p01_crc,
    compute_p01_crc,
    crc8_sae_j1850,
    protect_p01,
)


def _bitwise_crc8(data: bytes, init: int, xorout: int) -> int:
    """Textbook bit-by-bit CRC-8, poly 0x1D, MSB first: independent of the table."""
    crc = init
    for byte in data:
        crc ^= byte
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1D) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
    return crc ^ xorout


def test_sae_j1850_published_check_value() -> None:
    # Check value of CRC-8/SAE-J1850 in the CRC catalogue and in the
    # AUTOSAR CRC library specification (SWS_Crc, 8-bit SAE J1850 table).
    assert crc8_sae_j1850(b"123456789") == 0x4B
    # AUTOSAR SWS_Crc example rows for CRC8 (SAE J1850).
    assert crc8_sae_j1850(bytes([0x00, 0x00, 0x00, 0x00])) == 0x59
    assert crc8_sae_j1850(bytes([0xF2, 0x01, 0x83])) == 0x37
    assert crc8_sae_j1850(bytes([0x0F, 0xAA, 0x00, 0x55])) == 0x79
    assert crc8_sae_j1850(bytes([0xFF, 0xFF, 0xFF, 0xFF])) == 0x74


def test_table_matches_bitwise_and_autosar_e2e_crc() -> None:
    rng = random.Random(1)
    assert len(CRC8_TABLE) == 256
    for _ in range(200):
        data = bytes(rng.randrange(256) for _ in range(rng.randrange(1, 12)))
        expected = _bitwise_crc8(data, 0xFF, 0xFF)
        assert crc8_sae_j1850(data) == expected
        assert e2e.crc.calculate_crc8(data) == expected


def test_p01_crc_matches_autosar_e2e_package() -> None:
    rng = random.Random(2)
    for _ in range(300):
        length = rng.randrange(2, 9)
        payload = bytearray(rng.randrange(256) for _ in range(length))
        data_id = rng.randrange(0x10000)
        ours = protect_p01(payload, data_id)
        ref = bytearray(payload)
        e2e.p01.e2e_p01_protect(ref, data_id, data_id_mode=e2e.p01.E2E_P01_DATAID_BOTH,
                                increment_counter=False)
        assert ours == ref
        assert check_p01_crc(ours, data_id)
        # the reference check also rejects the invalid counter value 15
        valid_counter = (ours[1] & 0x0F) != 15
        assert e2e.p01.e2e_p01_check(bytearray(ours), data_id) is valid_counter


def test_p01_crc_is_poly_0x1d_with_zero_start_over_data_id_then_payload() -> None:
    payload = bytes([0x00, 0x03, 1, 2, 3, 4, 5, 6])
    data_id = 0x1101
    reference = _bitwise_crc8(bytes([0x01, 0x11]) + payload[1:], 0x00, 0x00)
    assert compute_p01_crc(payload, data_id) == reference == 0x45


def test_protect_writes_counter_nibble_only() -> None:
    out = protect_p01(bytes([0, 0xA7, 9]), 0x1234, counter=3)
    assert out[1] == 0xA3
    with pytest.raises(ValueError):
        protect_p01(bytes([0, 0]), 0x1234, counter=16)
    with pytest.raises(ValueError):
        compute_p01_crc(bytes([0]), 1)


def test_data_id_masquerade_is_detected() -> None:
    frame = protect_p01(bytes(8), 4353, counter=1)
    assert check_p01_crc(frame, 4353)
    assert not check_p01_crc(frame, 4354)


def test_sequence_ok_repeat_skip_wrap() -> None:
    st = P01CheckState(max_delta_counter=1)
    assert st.update(13) == (P01Status.INITIAL, 0)
    assert st.update(14) == (P01Status.OK, 1)
    assert st.update(0) == (P01Status.OK, 1)  # wrap 14 -> 0
    assert st.update(0) == (P01Status.REPEATED, 0)
    assert st.last_counter == 0
    assert st.update(2) == (P01Status.WRONG_SEQUENCE, 2)
    # AUTOSAR E2E_P01Check: no resynchronisation on a wrong sequence, the
    # reference stays 0, so the genuine next frame (1) is OK and the jumped
    # one's successor (3) is not
    assert st.last_counter == 0
    assert st.update(3) == (P01Status.WRONG_SEQUENCE, 3)
    assert st.update(1) == (P01Status.OK, 1)


def test_a_crc_passing_frame_with_a_wrong_counter_does_not_drop_the_next_genuine_one() -> None:
    st = P01CheckState(max_delta_counter=1)
    for c in (0, 1, 2, 3):
        st.update(c)
    assert st.update(9)[0] is P01Status.WRONG_SEQUENCE  # collision or foreign frame
    assert st.update(4) == (P01Status.OK, 1)  # the genuine sequence goes on


def test_sequence_some_lost_up_to_max_delta() -> None:
    st = P01CheckState(max_delta_counter=3)
    st.update(12)
    assert st.update(0) == (P01Status.OK_SOME_LOST, 3)  # 12 -> 0 skips 13, 14
    assert st.update(4) == (P01Status.WRONG_SEQUENCE, 4)


def test_no_new_data_widens_allowed_delta() -> None:
    st = P01CheckState(max_delta_counter=1)
    st.update(5)
    assert st.no_new_data() is P01Status.NO_NEW_DATA
    assert st.update(7) == (P01Status.OK_SOME_LOST, 2)
    # the widening ends with the accepted frame
    assert st.update(9) == (P01Status.WRONG_SEQUENCE, 2)


def test_invalid_max_delta_rejected() -> None:
    with pytest.raises(ValueError):
        P01CheckState(max_delta_counter=0)
    with pytest.raises(ValueError):
        P01CheckState(max_delta_counter=15)
