"""The feedback's period index (dbc/freshness.py): the counter/freshness pair and the check."""

from __future__ import annotations

import numpy as np
import pytest

from dbc import load_contract
from dbc.freshness import CYCLE, FreshnessCheck, period_mod_cycle


def test_counter_and_freshness_give_the_period_mod_240():
    assert CYCLE == 240
    for k in range(3 * CYCLE):
        assert period_mod_cycle(k % 15, k % 16) == k % CYCLE
    # the pairs that no period has do not exist: 15 x 16 = 240 pairs, all used
    assert len({period_mod_cycle(c, f) for c in range(15) for f in range(16)}) == CYCLE


def _stream(check, periods, steps):
    return [check.check(p % 15, p % 16, k) for p, k in zip(periods, steps)]


@pytest.mark.parametrize("d", [1, 2, 7, 15, 16, 100, 239])
def test_lockstep_refuses_every_delay_that_is_not_a_multiple_of_240(d):
    check = FreshnessCheck(0)
    assert all(_stream(check, range(1000, 1050), range(50)))
    # from step 50 on, the frames of period 1000 + k - d
    assert not any(_stream(check, range(1050 - d, 1100 - d), range(50, 100)))
    # and the genuine stream is taken again when it comes back
    assert all(_stream(check, range(1100, 1110), range(100, 110)))


def test_lockstep_a_delay_of_240_is_the_scheme_s_limit():
    check = FreshnessCheck(0)
    assert all(_stream(check, range(1000, 1050), range(50)))
    assert all(_stream(check, range(1050 - 240, 1060 - 240), range(50, 60)))


def test_realtime_window_takes_jitter_and_refuses_what_is_older_than_the_last_frame():
    check = FreshnessCheck(2, reanchor_after=5)
    assert all(_stream(check, range(10), range(10)))
    # the ECU stepped twice on its own clock: the next frame is 2 behind its count
    assert check.check(10 % 15, 10 % 16, 12)
    # a frame not newer than the last one taken (a repeat, or a replay's start)
    assert not check.check(10 % 15, 10 % 16, 13)
    assert not check.check(9 % 15, 9 % 16, 13)
    # a frame 3 behind the expected period is outside the window
    assert not check.check(11 % 15, 11 % 16, 16)
    # after reanchor_after periods without a fresh frame, the next one is the reference
    assert check.check(20 % 15, 20 % 16, 19)
    assert check.check(21 % 15, 21 % 16, 20)


def test_the_window_is_bounded_by_half_the_cycle():
    FreshnessCheck(119)
    with pytest.raises(ValueError):
        FreshnessCheck(120)


def test_the_transmitter_writes_the_sequence_index_and_columns_agree():
    wc = load_contract()
    tx, tx_cols = wc.transmitter("EncoderFeedback"), wc.transmitter("EncoderFeedback")
    frames = [wc.decode(tx.pack({"Speed": 1.0})) for _ in range(40)]
    assert [(f["Counter"], f["Freshness"]) for f in frames] == [(n % 15, n % 16) for n in range(40)]
    # a forced counter (fault injection) gives the freshness it wants
    f = wc.decode(tx.pack({"Freshness": 7}, counter=3))
    assert (f["Counter"], f["Freshness"]) == (3, 7)
    data = tx_cols.pack_columns({"Speed": np.ones(40)}, 40)
    again = wc.transmitter("EncoderFeedback")
    assert [bytes(r) for r in data] == [bytes(again.pack_data({"Speed": 1.0})) for _ in range(40)]
