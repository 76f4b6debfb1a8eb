"""atheris harness: the ECU core fed mutated frame streams (see fuzz/README.md).

An input is read as a sequence of periods. Each period starts from the
genuine frames a healthy plant and bench would send (CRC and alive counter
correct) and applies the edits the input's bytes choose: drop a frame, flip
bits, change the identifier, the length or the frame flags, add a frame of
random bytes. The ECU core must never raise, every DriveCommand it sends must
decode inside the DBC ranges with |i_s| within the preset's current limit,
and after ``feedback_timeout_periods`` periods without a good encoder frame
it must be in its safe state.
"""

from __future__ import annotations

import math
import os
import sys
import time

import atheris

#: ``--volume N``: no coverage guidance, N frames of random edits as fast as
#: the uninstrumented core takes them (the atheris pass reaches a few hundred
#: periods a second; this one some tens of thousands)
VOLUME = int(sys.argv[sys.argv.index("--volume") + 1]) if "--volume" in sys.argv else 0

if VOLUME:
    from controller.core import EcuCore
    from controller.preset import load_preset
    from controller.safety import EcuState
    from dbc import FrameStatus, load_contract
else:
    # Coverage of the frame checks and the safety logic; the control law (FOC,
    # controllers, FDI) is left uninstrumented: it runs on numbers the checks
    # let through, and instrumenting it costs half the executions.
    with atheris.instrument_imports(include=["dbc", "controller.core", "controller.safety"]):
        from controller.core import EcuCore
        from controller.preset import load_preset
        from controller.safety import EcuState
        from dbc import FrameStatus, load_contract

import can

TS = 1e-3
CONTRACT = load_contract()
PRESET = load_preset("default")
TIMEOUT = PRESET.safety.feedback_timeout_periods
I_MAX = PRESET.limits.current_max
IDS = [CONTRACT.frame_id(n) for n in CONTRACT.message_names]
CMD_ID = CONTRACT.frame_id("DriveCommand")
ENC_ID = CONTRACT.frame_id("EncoderFeedback")
STATS = {"frames": 0, "periods": 0, "written": 0.0}
#: libFuzzer ends the process without running Python's exit handlers, so the
#: frame count goes to this file (make fuzz reads it) about once a second
STATS_FILE = os.environ.get("FUZZ_STATS_FILE")


def _count(frames: int) -> None:
    STATS["frames"] += frames
    STATS["periods"] += 1
    now = time.monotonic()
    if STATS_FILE and now - STATS["written"] > 1.0:
        STATS["written"] = now
        with open(STATS_FILE, "w") as f:
            f.write(f"{STATS['frames']} {STATS['periods']}\n")


class _Plant:
    """Genuine traffic: the plant's feedback and the bench's set-point."""

    def __init__(self) -> None:
        self.enc = CONTRACT.transmitter("EncoderFeedback")
        self.cur = CONTRACT.transmitter("PhaseCurrents")
        self.bench = CONTRACT.transmitter("BenchSetpoint")

    def period(self, k: int, t: float) -> list[can.Message]:
        frames = [self.enc.pack({"Position": (37 * k) % 65536, "Speed": 100.0, "Edges": 0}, timestamp=t),
                  self.cur.pack({"Ia": 5.0, "Ib": -2.5, "Ic": -2.5}, timestamp=t)]
        if k % 10 == 0:
            frames.append(self.bench.pack({"SpeedRef": 100.0, "FluxRef": 1.0, "Enable": 1,
                                           "ResetSafeState": 0, "ControllerMode": 0,
                                           "FdiEnable": 1}, timestamp=t))
        return frames


def _mutate(fdp: atheris.FuzzedDataProvider, msg: can.Message) -> can.Message | None:
    """The genuine *msg*, or an edit of it that the input's bytes choose (None: dropped)."""
    op = fdp.ConsumeIntInRange(0, 7)
    data = bytearray(msg.data)
    arb, ext, remote, error, fd = msg.arbitration_id, False, False, False, False
    if op == 0:
        return msg
    if op == 1:
        return None
    if op == 2 and data:  # one bit flipped
        data[fdp.ConsumeIntInRange(0, len(data) - 1)] ^= 1 << fdp.ConsumeIntInRange(0, 7)
    elif op == 3:  # another length
        data = bytearray(fdp.ConsumeBytes(fdp.ConsumeIntInRange(0, 8)))
    elif op == 4:  # the payload on another of the drive's identifiers
        arb = IDS[fdp.ConsumeIntInRange(0, len(IDS) - 1)]
    elif op == 5:  # frame flags
        ext, remote, error, fd = (fdp.ConsumeBool() for _ in range(4))
    elif op == 6:  # random payload of the right length
        data = bytearray(fdp.ConsumeBytes(8).ljust(8, b"\0"))
    else:  # the CRC/counter byte or the last byte replaced
        data[-1:] = bytes([fdp.ConsumeIntInRange(0, 255)]) if data else b""
    return can.Message(timestamp=msg.timestamp, arbitration_id=arb, is_extended_id=ext,
                       is_remote_frame=remote, is_error_frame=error, is_fd=fd,
                       data=bytes(data), check=False)


def _carries_encoder(msg: can.Message) -> bool:
    """Could this frame be taken for encoder feedback at all (classic data frame, its id)?"""
    return (msg.arbitration_id == ENC_ID and not msg.is_extended_id and not msg.is_remote_frame
            and not msg.is_error_frame)


def test_one_input(raw: bytes) -> None:
    fdp = atheris.FuzzedDataProvider(raw)
    core = EcuCore(PRESET, CONTRACT, TS)
    plant = _Plant()
    rx = CONTRACT.receiver(max_delta_counter=14, names=["DriveCommand"])
    without_encoder = 0
    ran = False
    k = 0
    while fdp.remaining_bytes() > 0 and k < 200:
        t = k * TS
        frames = [m for m in (_mutate(fdp, msg) for msg in plant.period(k, t)) if m is not None]
        if fdp.ConsumeIntInRange(0, 15) == 0:  # a stranger's frame
            frames.append(can.Message(timestamp=t, arbitration_id=fdp.ConsumeIntInRange(0, 0x7FF),
                                      data=fdp.ConsumeBytes(8), check=False))
        _count(len(frames))
        result = core.step(t, frames)
        for sent in result.frames:
            if sent.arbitration_id == CMD_ID:
                res = rx.check(sent)
                assert res.status in (FrameStatus.OK, FrameStatus.OK_SOME_LOST), res.status
                v = res.values
                # packing rounds each axis to 1 mA: at most 0.71 mA on the magnitude
                assert math.hypot(v["IsdRef"], v["IsqRef"]) <= I_MAX + 0.001, v
        # no frame that could even pass as encoder feedback: once the drive has
        # run (INIT lasts until both feedbacks came once), the watchdog must trip
        without_encoder = 0 if any(map(_carries_encoder, frames)) else without_encoder + 1
        ran = ran or core.state is EcuState.RUN
        if ran and without_encoder > TIMEOUT:
            assert core.state is EcuState.SAFE_STATE, (k, core.state)
        k += 1


def volume(frames: int, seed: int = 0) -> int:
    """Random inputs until *frames* frames went through the core; 0, or 1 with the failing input kept."""
    import random

    rng = random.Random(seed)
    start = time.perf_counter()
    while STATS["frames"] < frames:
        raw = rng.randbytes(rng.randrange(64, 2048))
        try:
            test_one_input(raw)
        except Exception:
            name = f"crash-volume-{seed}-{STATS['periods']}"
            with open(os.path.join(os.environ.get("FUZZ_OUT", "."), name), "wb") as f:
                f.write(raw)
            print(f"fuzz_ecu_stream: failure, input written to {name}", file=sys.stderr)
            raise
    wall = time.perf_counter() - start
    print(f"fuzz_ecu_stream: volume pass: {STATS['frames']} fuzzed frames in {STATS['periods']} "
          f"periods through EcuCore.step, {wall:.1f} s, {STATS['frames'] / wall:.0f} frames/s")
    return 0


if __name__ == "__main__":
    if VOLUME:
        sys.exit(volume(VOLUME))
    atheris.Setup(sys.argv, test_one_input)
    atheris.Fuzz()
