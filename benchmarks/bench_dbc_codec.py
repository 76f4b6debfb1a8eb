"""Cost per frame of the dbc codec next to plain cantools encode/decode, in one run.

Run: ``python benchmarks/bench_dbc_codec.py [--frames N]``.  Prints
microseconds per frame (best of several repeats, so the figure is the cost,
not the scheduler's noise) and the share of one 1 ms control period that the
bench's ~8 pack and ~8 check calls take.
"""

from __future__ import annotations

import argparse
import timeit

import cantools

from dbc import load_contract
from dbc.e2e import compute_p01_crc

VALUES = {"Position": 12, "Speed": 151.8, "Edges": 3}
NAME = "EncoderFeedback"


def best_us(fn, number: int, repeat: int = 5) -> float:
    """Best mean time of *fn* over *repeat* runs of *number* calls (microseconds)."""
    return min(timeit.repeat(fn, number=number, repeat=repeat)) / number * 1e6


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=20000, help="calls per repeat")
    n = parser.parse_args().frames

    wc = load_contract()
    db = cantools.database.load_file(str(wc.path))
    message = db.get_message_by_name(NAME)
    full = {f"{NAME}_{k}": v for k, v in VALUES.items()} | {f"{NAME}_CRC": 0, f"{NAME}_Counter": 0}
    payload = message.encode(full, strict=False)

    tx = wc.transmitter(NAME)
    frames = [tx.pack(VALUES, timestamp=k * 1e-3) for k in range(n)]
    data_id = wc.data_id(NAME)

    rows = []
    rows.append(("cantools Message.encode(strict=False)", best_us(
        lambda: message.encode(full, strict=False), n)))
    rows.append(("cantools Message.decode(decode_choices=False)", best_us(
        lambda: message.decode(payload, decode_choices=False), n)))
    rows.append(("E2E P01 CRC alone (compute_p01_crc)", best_us(
        lambda: compute_p01_crc(payload, data_id), n)))
    rows.append(("dbc pack_data (clamp + encode + protect)", best_us(
        lambda: tx.pack_data(VALUES), n)))
    pack_us = best_us(lambda: tx.pack(VALUES, timestamp=0.0), n)
    rows.append(("dbc Transmitter.pack -> can.Message", pack_us))

    def check_all() -> None:
        # a fresh receiver each repeat, so every frame is in sequence (status OK)
        rx = wc.receiver()
        for msg in frames:
            rx.check(msg)

    check_us = min(timeit.repeat(check_all, number=1, repeat=5)) / n * 1e6
    rows.append(("dbc Receiver.check (E2E check + decode + range)", check_us))
    rows.append(("dbc WireContract.decode (no E2E)", best_us(lambda: wc.decode(frames[0]), n)))

    width = max(len(r[0]) for r in rows)
    print(f"{NAME}, {n} calls per repeat, best of 5")
    for label, us in rows:
        print(f"  {label:<{width}}  {us:7.2f} us/frame")
    enc, dec = rows[0][1], rows[1][1]
    # The dbc codec does not call cantools per frame (shift/mask codec built
    # from cantools' layout), so compare whole costs rather than subtract.
    print(f"  pack+protect  / cantools encode: {pack_us / enc:5.2f}x "
          f"(the CRC itself is {rows[2][1]:.2f} us)")
    print(f"  check+unpack  / cantools decode: {check_us / dec:5.2f}x "
          f"(includes E2E state, range check and the result object)")
    per_period = 8 * (pack_us + check_us)
    print(f"  8 pack + 8 check per 1 ms period: {per_period:.1f} us "
          f"= {per_period / 1000 * 100:.1f} % of the period "
          f"(codec alone allows {1000 / per_period:.0f}x real time)")


if __name__ == "__main__":
    main()
