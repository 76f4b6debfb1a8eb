"""Properties of the frame checker (dbc/contract.py) and of E2E Profile 1 (dbc/e2e.py).

The CRC and the protection are held against the independent ``autosar-e2e``
package; the sequence state machine, which that package does not have, against
a model written here from the AUTOSAR E2E Profile 1 check (SWS E2ELibrary,
E2E_P01Check): delta = (received - last) mod 15, 0 repeated, 1 ok, up to the
allowed delta (MaxDeltaCounter, grown by one per period without new data)
some lost, beyond it a wrong sequence that leaves the reference counter as it
was (E2E_P01Check updates LastValidCounter only on an accepted frame).
"""

from __future__ import annotations

import can
import cantools
import e2e.p01
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from dbc import FrameStatus, load_contract
from dbc.e2e import P01CheckState, P01Status, check_p01_crc, protect_p01

CONTRACT = load_contract()
DB = cantools.database.load_file(str(CONTRACT.path))
RECEIVED = ("EncoderFeedback", "PhaseCurrents", "BenchSetpoint")
FAST = settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])

frames = st.builds(
    lambda ident, ext, data, remote, error, ts: can.Message(
        timestamp=ts, arbitration_id=ident if ext else ident & 0x7FF, is_extended_id=ext,
        data=data, is_remote_frame=remote, is_error_frame=error),
    st.one_of(st.sampled_from([CONTRACT.frame_id(n) for n in RECEIVED]),
              st.integers(0, 0x1FFFFFFF)),
    st.booleans(), st.binary(max_size=8), st.booleans(), st.booleans(),
    st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.just(1000.0)))


@FAST
@given(st.lists(frames, max_size=20))
def test_the_checker_never_raises_and_usable_values_are_in_range(msgs):
    rx = CONTRACT.receiver(1, names=RECEIVED)
    for msg in msgs:
        res = rx.check(msg)
        assert isinstance(res.status, FrameStatus)
        if res.usable:
            spec = DB.get_message_by_name(res.name)
            for sig in spec.signals:
                short = sig.name.split("_", 1)[1]
                if short in res.values and sig.minimum is not None:
                    assert sig.minimum - 1e-9 <= res.values[short] <= sig.maximum + 1e-9


#: received messages with E2E protection (a CRC signal): all of them
PROTECTED = tuple(n for n in RECEIVED
                  if any(sig.name.endswith("_CRC") for sig in DB.get_message_by_name(n).signals))


def test_every_received_message_is_protected():
    # BenchSetpoint too (D09): it carries the safe-state reset request
    assert PROTECTED == ("EncoderFeedback", "PhaseCurrents", "BenchSetpoint")


@FAST
@given(st.sampled_from(PROTECTED), st.integers(0, 63), st.data())
def test_a_single_bit_flip_of_a_protected_frame_is_never_ok(name, bit, data):
    tx = CONTRACT.transmitter(name)
    rx = CONTRACT.receiver(1, names=RECEIVED)
    good = tx.pack(_some_values(name, data), timestamp=1.0)
    assert rx.check(good).status in (FrameStatus.OK, FrameStatus.OK_SOME_LOST)
    flipped = bytearray(good.data)
    flipped[bit // 8] ^= 1 << (bit % 8)
    bad = can.Message(timestamp=1.001, arbitration_id=good.arbitration_id,
                      is_extended_id=good.is_extended_id, data=flipped)
    # CRC-8 (0x1D) detects every single-bit error of these short frames
    assert rx.check(bad).status == FrameStatus.WRONG_CRC


def _some_values(name, data):
    out = {}
    for sig in DB.get_message_by_name(name).signals:
        short = sig.name.split("_", 1)[1]
        if short in ("Crc", "Counter", "CRC", "AliveCounter"):
            continue
        lo = sig.minimum if sig.minimum is not None else 0.0
        hi = sig.maximum if sig.maximum is not None else 0.0
        out[short] = data.draw(st.floats(lo, hi, allow_nan=False), label=short)
    return out


@FAST
@given(st.binary(min_size=2, max_size=8), st.integers(0, 0xFFFF), st.integers(0, 14))
@example(b"\x00\x00", 0, 0)
@example(b"\xff" * 8, 0xFFFF, 14)
def test_protection_matches_autosar_e2e(payload, data_id, counter):
    ours = protect_p01(payload, data_id, counter)
    ref = bytearray(payload)
    ref[1] = (ref[1] & 0xF0) | counter
    e2e.p01.e2e_p01_protect(ref, data_id, data_id_mode=e2e.p01.E2E_P01_DATAID_BOTH,
                            increment_counter=False)
    assert ours == ref
    assert check_p01_crc(ours, data_id) and e2e.p01.e2e_p01_check(bytearray(ours), data_id)


@FAST
@given(st.binary(min_size=2, max_size=8), st.integers(0, 0xFFFF))
def test_crc_check_agrees_with_autosar_e2e_on_any_bytes(payload, data_id):
    counter_valid = (payload[1] & 0x0F) != 15
    assert e2e.p01.e2e_p01_check(bytearray(payload), data_id) == (
        check_p01_crc(payload, data_id) and counter_valid)


def _model(events, max_delta):
    """The AUTOSAR Profile 1 sequence check, written from the specification."""
    last, missed, out = None, 0, []
    for ev in events:
        if ev is None:
            missed = min(missed + 1, 14)
            out.append(("no_new_data", None))
            continue
        if last is None:
            last, missed = ev, 0
            out.append(("initial", 0))
            continue
        delta = (ev - last) % 15
        if delta == 0:
            out.append(("repeated", 0))
            continue
        allowed = min(max_delta + missed, 14)
        if delta > allowed:  # the reference stays: no resynchronisation on a wrong sequence
            out.append(("wrong_sequence", delta))
            continue
        last, missed = ev, 0
        out.append(("ok" if delta == 1 else "ok_some_lost", delta))
    return out


@FAST
@given(st.lists(st.one_of(st.none(), st.integers(0, 14)), max_size=60), st.integers(1, 14))
def test_sequence_state_machine_matches_the_specification(events, max_delta):
    state = P01CheckState(max_delta_counter=max_delta)
    got = []
    for ev in events:
        if ev is None:
            got.append((state.no_new_data().value, None))
        else:
            status, delta = state.update(ev)
            got.append((status.value, delta))
    assert got == _model(events, max_delta)
    assert all(s in {m.value for m in P01Status} for s, _ in got)
