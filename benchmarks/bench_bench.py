"""Real-time factor of the paper's Test 2 on the embedded default bus, with and without Rerun.

Runs ``drive-emulator bench --scenario paper-test2`` (18 s simulated plus 0.3 s
pre-magnetisation, lockstep, both nodes in this process on the virtual bus)
in one process, with ``--rerun off`` and saving ``run.rrd``, each with the
frame path as it is now ("new": the compiled per-message packers of the
ECU's frames, ``bus.log`` formatted and written in blocks, a waiting frame
taken off the virtual bus directly, the ECU's control law compiled:
``controller.law_kernel``) and as it was ("old": ``Transmitter.pack`` from
a dict per frame, python-can's candump writer a line at a time,
python-can's ``recv`` a frame, ``emulator.framepath.use_old_frame_path``;
the law on its Python objects, ``EcuCore(law="python")``), runs
interleaved so that a change in machine load hits every variant. It prints
each real-time factor (simulated time / wall time of the run loop, as the
bench itself measures it; the report and plots written afterwards are not
in it), old beside new, and the Rerun overhead. Targets (issue, for a
machine about 2x faster than a busy 2-core one): at least 30x without Rerun;
Rerun costing less than 20 % extra wall time.

``--profile`` prints instead where a period's time goes, for the old and the
new frame path of the same process (the control law is the compiled kernel
in both columns; benchmarks/bench_ecu_core.py sets it beside the Python one): plant (``DrivePlant.sample`` +
``advance``), ECU law (``EcuCore._period`` + ``_take_feedback``), frame pack
(the ECU's ``_frames`` and every ``Transmitter.pack`` of both nodes), frame
check (the ECU's ``_receive`` and the plant's ``PlantNode.accept``/
``startup_frame``), bus log writing (``FrameLog``), bus (the virtual bus's
``send``/``recv``/``drain``), Rerun (``_rerun_block``, when on) and the
rest of the loop (fault injection, the period bookkeeping, the trace rows).
Method: ``time.perf_counter_ns`` accumulators around those functions,
*exclusive* (a wrapped call inside another is taken out of the outer one:
``_frames`` calling ``Transmitter.pack`` is counted once), not cProfile,
which costs every Python call a hook and so inflates the many small
Python functions of the frame path against the compiled plant kernel. The
wrappers' own cost (measured on a no-op in the same process, times the
calls) is printed as its own row and taken out of "rest"; the uninstrumented
wall time of the same variant is printed beside the instrumented one. As
the reference for the machine, the plant alone: a fresh plant of the
scenario stepped with the run's own recorded commands, in the same process.

Usage: python benchmarks/bench_bench.py [--repeat N] [--profile [--rerun off|save]]
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

from emulator import bench, framepath


def run_once(rerun: str, out: Path, scenario: str = "paper-test2") -> dict:
    parser = argparse.ArgumentParser()
    bench.add_arguments(parser)
    args = parser.parse_args(["--scenario", scenario, "--preset", "default",
                              "--out", str(out), "--rerun", rerun, "--quiet"])
    status = bench.main(args)
    if status != 0:
        raise SystemExit(f"bench run failed with status {status}")
    return json.loads((out / "report.json").read_text())["timing"]


def run_variant(old: bool, rerun: str, out: Path) -> dict:
    """One bench run; *old*: the reference frame path and the Python control law."""
    from controller import core

    saved = core.DEFAULT_LAW
    core.DEFAULT_LAW = "python" if old else "kernel"
    try:
        with framepath.use_old_frame_path(old):
            return run_once(rerun, out)
    finally:
        core.DEFAULT_LAW = saved


# --------------------------------------------------------------------------- profile

#: the table's rows, in order (the categories of :class:`Split`)
ROWS = ("plant", "ECU law", "frame pack", "frame check", "bus log writing", "bus", "Rerun")


class Split:
    """Exclusive wall time (ns) and calls per category of wrapped functions."""

    def __init__(self) -> None:
        self.ns: dict[str, int] = {}
        self.calls: dict[str, int] = {}
        self._stack: list[int] = []
        self._undo: list[tuple[object, str, object]] = []

    def wrap(self, owner: object, attr: str, category: str) -> None:
        orig = owner.__dict__[attr] if isinstance(owner, type) else getattr(owner, attr)
        if isinstance(owner, type) and isinstance(orig, (staticmethod, classmethod)):
            raise TypeError(f"{attr}: only plain functions are wrapped")
        call = orig
        clock = time.perf_counter_ns
        stack = self._stack
        ns = self.ns
        calls = self.calls
        ns.setdefault(category, 0)
        calls.setdefault(category, 0)

        def timed(*args, **kwargs):
            t0 = clock()
            stack.append(0)
            try:
                return call(*args, **kwargs)
            finally:
                dt = clock() - t0
                inner = stack.pop()
                ns[category] += dt - inner
                calls[category] += 1
                if stack:
                    stack[-1] += dt

        self._undo.append((owner, attr, orig))
        setattr(owner, attr, timed)

    def restore(self) -> None:
        for owner, attr, orig in reversed(self._undo):
            setattr(owner, attr, orig)
        self._undo.clear()


def wrapper_cost_ns() -> float:
    """Wall time one wrapped call adds (ns), measured on a no-op in this process."""

    class Probe:
        def noop(self):
            return None

    probe = Probe()
    n = 200_000
    best_raw = best_wrapped = float("inf")
    for _ in range(3):
        t0 = time.perf_counter_ns()
        for _ in range(n):
            probe.noop()
        best_raw = min(best_raw, time.perf_counter_ns() - t0)
    split = Split()
    split.wrap(Probe, "noop", "probe")
    try:
        for _ in range(3):
            t0 = time.perf_counter_ns()
            for _ in range(n):
                probe.noop()
            best_wrapped = min(best_wrapped, time.perf_counter_ns() - t0)
    finally:
        split.restore()
    return (best_wrapped - best_raw) / n


#: frames (and periods) of the run the per-part comparison replays
CAPTURE = 3000


def profile_once(rerun: str, out: Path, old: bool) -> tuple:
    """One instrumented bench run: the split, the loop's wall time (ns), periods, commands
    and the inputs :func:`parts` replays (ECU signals, measurements, logged frames)."""
    from controller.core import EcuCore
    from dbc.contract import Transmitter
    from emulator import node as node_mod
    from emulator.plant import DrivePlant

    split = Split()
    commands: list = []
    captured: dict = {"signals": [], "measurements": [], "log": []}
    loop = {"ns": 0}
    plain = [(DrivePlant, "advance", DrivePlant.advance), (DrivePlant, "sample", DrivePlant.sample),
             (EcuCore, "_period", EcuCore._period),
             (bench.FrameLog, "__call__", bench.FrameLog.__call__)]
    plain_lockstep = node_mod.run_lockstep

    def lockstep_timed(*args, **kwargs):
        t0 = time.perf_counter_ns()
        try:
            return plain_lockstep(*args, **kwargs)
        finally:
            loop["ns"] += time.perf_counter_ns() - t0

    # bench.run_bench imports run_lockstep from emulator.node when it runs
    node_mod.run_lockstep = lockstep_timed
    try:
        split.wrap(DrivePlant, "sample", "plant")
        split.wrap(DrivePlant, "advance", "plant")
        split.wrap(EcuCore, "_period", "ECU law")
        split.wrap(bench.FrameLog, "__call__", "bus log writing")
        # the recorders go around the timed wrappers, so that their own
        # appends are in no row (only in "rest")
        timed_advance = DrivePlant.advance

        def advance_recorded(self, command, *args, **kwargs):
            commands.append(command)  # outside the plant's accumulator
            return timed_advance(self, command, *args, **kwargs)

        DrivePlant.advance = advance_recorded
        timed_sample, timed_period, timed_log = (DrivePlant.sample, EcuCore._period,
                                                 bench.FrameLog.__call__)

        def sample_recorded(self, *args, **kwargs):
            m = timed_sample(self, *args, **kwargs)
            captured["measurements"].append(m)
            return m

        def period_recorded(self, *args, **kwargs):
            out = timed_period(self, *args, **kwargs)
            captured["signals"].append(out)
            return out

        def log_recorded(self, msg, t, is_rx):
            if len(captured["log"]) < CAPTURE:
                captured["log"].append((msg, t, is_rx))
            return timed_log(self, msg, t, is_rx)

        DrivePlant.sample, EcuCore._period = sample_recorded, period_recorded
        bench.FrameLog.__call__ = log_recorded
        split.wrap(EcuCore, "_take_feedback", "ECU law")
        split.wrap(EcuCore, "_frames", "frame pack")
        split.wrap(Transmitter, "pack", "frame pack")
        split.wrap(EcuCore, "_receive", "frame check")
        split.wrap(node_mod.PlantNode, "accept", "frame check")
        split.wrap(node_mod.PlantNode, "startup_frame", "frame check")
        split.wrap(bench.LockstepVirtualBus, "send", "bus")
        split.wrap(bench.LockstepVirtualBus, "recv", "bus")
        split.wrap(bench.LockstepVirtualBus, "drain", "bus")
        split.wrap(bench, "_rerun_block", "Rerun")
        with framepath.use_old_frame_path(old):
            timing = run_once(rerun, out)
    finally:
        split.restore()
        node_mod.run_lockstep = plain_lockstep
        for owner, attr, fun in plain:
            setattr(owner, attr, fun)
    periods = round(timing["sim_time_s"] / 1e-3)
    return split, float(loop["ns"]), periods, commands, captured


def plant_alone_us(commands: list) -> float:
    """The plant alone: a fresh paper-test2 plant stepped with *commands*, µs a period."""
    from dbc import load_contract
    from emulator.scenario import load_scenario

    best = float("inf")
    for _ in range(2):
        plant = load_scenario("paper-test2", load_contract()).plant()
        sample, advance = plant.sample, plant.advance
        t0 = time.perf_counter_ns()
        for cmd in commands:
            sample()
            advance(cmd)
        best = min(best, (time.perf_counter_ns() - t0) / len(commands) / 1e3)
    return best


def parts(captured: dict, rounds: int = 15) -> dict[str, tuple[float, float, float]]:
    """Old and new cost of each changed part on the run's own inputs, interleaved.

    Each part is replayed over :data:`CAPTURE` items of the profiled run,
    the old and the new path alternately, *rounds* times; the best of each
    is kept (on a shared machine the best is the least disturbed).
    Returns part -> (old ns, new ns, items a period).
    """
    from controller import core as core_mod
    from controller.core import EcuCore
    from controller.preset import load_preset
    from dbc import load_contract
    from emulator import fault_injection
    from emulator.scenario import load_scenario

    contract = load_contract()
    scenario = load_scenario("paper-test2", contract)
    preset = load_preset("default")
    signals = captured["signals"][:CAPTURE]
    measurements = captured["measurements"][:CAPTURE]
    logged = captured["log"][:CAPTURE]
    tmp = Path(tempfile.mkdtemp())

    def ecu_pack() -> int:
        core = EcuCore(preset, contract, scenario.control_period)
        if core_mod.COMPILED_FRAMES:
            core._make_packers()  # made once a run, outside the timed loop
        frames = core._frames
        t0 = time.perf_counter_ns()
        for k, (sig, due) in enumerate(signals):
            frames(sig, due, k)
        return time.perf_counter_ns() - t0

    def plant_pack() -> int:
        from emulator.fault_injection import FaultInjector

        inj = FaultInjector.from_scenario(scenario, contract)
        frames = inj.frames
        t0 = time.perf_counter_ns()
        for k, m in enumerate(measurements):
            frames(k, m.t, m)
        return time.perf_counter_ns() - t0

    def log_write() -> int:
        log = bench.FrameLog([tmp / "bus.log"], "virtual", True)
        t0 = time.perf_counter_ns()
        for msg, t, is_rx in logged:
            log(msg, t, is_rx)
        log.close()
        return time.perf_counter_ns() - t0

    def bus_recv() -> int:
        channel = f"profile-{time.monotonic_ns()}"
        tx = bench.LockstepVirtualBus(channel=channel, preserve_timestamps=True)
        rx = bench.LockstepVirtualBus(channel=channel, preserve_timestamps=True)
        try:
            for msg, _, _ in logged:
                tx.send(msg)
            recv = rx.recv
            t0 = time.perf_counter_ns()
            for _ in logged:
                recv(0.0)
            return time.perf_counter_ns() - t0
        finally:
            tx.shutdown()
            rx.shutdown()

    # the flag each part reads, and items a period
    table = {
        "ECU frame pack (_frames)": (ecu_pack, (core_mod, "COMPILED_FRAMES"), len(signals), 1.0),
        "plant feedback pack": (plant_pack, (fault_injection, "COMPILED_FRAMES"),
                                len(measurements), 1.0),
        "bus log writing": (log_write, (bench, "BLOCK_LOG"), len(logged), None),
        "bus recv": (bus_recv, (bench, "FAST_RECV"), len(logged), None),
    }
    out = {}
    for part, (fun, (module, flag), items, per_period) in table.items():
        saved = getattr(module, flag)
        best = {True: float("inf"), False: float("inf")}
        try:
            for _ in range(rounds):
                for new in (False, True):
                    setattr(module, flag, new)
                    best[new] = min(best[new], fun() / items)
        finally:
            setattr(module, flag, saved)
        out[part] = (best[False], best[True], per_period)
    return out


def profile(rerun: str, repeat: int) -> int:
    cost = wrapper_cost_ns()
    results = {}
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(repeat):
            for label, old in (("old", True), ("new", False)):
                split, loop_ns, periods, commands, captured = profile_once(
                    rerun, Path(tmp) / f"prof-{label}-{i}", old)
                if label not in results or loop_ns < results[label][1]:
                    results[label] = (split, loop_ns, periods, commands, captured)
                # every row at its best over the repeats (the least disturbed)
                rows = results.setdefault(f"rows {label}", {})
                for row in ROWS:
                    rows[row] = min(rows.get(row, float("inf")), split.ns.get(row, 0))
                rows["calls"] = min(rows.get("calls", float("inf")), sum(split.calls.values()))
                rows["loop"] = min(rows.get("loop", float("inf")), loop_ns)
            for label, old in (("old", True), ("new", False)):
                timing = run_variant(old, rerun, Path(tmp) / f"plain-{label}-{i}")
                key = f"plain {label}"
                if key not in results or timing["wall_time_s"] < results[key]["wall_time_s"]:
                    results[key] = timing
        reference = plant_alone_us(results["new"][3])
        compared = parts(results["new"][4])
    sys.stdout.flush()
    print(f"\npaper-test2, lockstep, virtual bus, one process, rerun {rerun}: "
          "µs per period (exclusive perf_counter_ns accumulators)")
    print(f"{'':<24} {'old µs':>8} {'old %':>6}   {'new µs':>8} {'new %':>6}   {'new/old':>7}")
    table = {}
    for label in ("old", "new"):
        rows, periods = results[f"rows {label}"], results[label][2]
        per = {row: rows[row] / periods / 1e3 for row in ROWS}
        per["instrumentation (est.)"] = rows["calls"] * cost / periods / 1e3
        per["rest"] = rows["loop"] / periods / 1e3 - sum(per.values())
        per["total (instrumented)"] = rows["loop"] / periods / 1e3
        table[label] = per
    for row in (*ROWS, "instrumentation (est.)", "rest", "total (instrumented)"):
        o, n = table["old"][row], table["new"][row]
        total_o, total_n = table["old"]["total (instrumented)"], table["new"]["total (instrumented)"]
        ratio = f"{n / o:7.2f}" if o > 0.05 else f"{'-':>7}"
        print(f"{row:<24} {o:8.1f} {100 * o / total_o:5.1f}%   {n:8.1f} {100 * n / total_n:5.1f}%"
              f"   {ratio}")
    plain = {label: results[f"plain {label}"] for label in ("old", "new")}
    for label in ("old", "new"):
        t = plain[label]
        print(f"uninstrumented {label}: {1e6 * t['wall_time_s'] / results[label][2]:.1f} µs per "
              f"period, real-time factor {t['real_time_factor']:.1f}x")
    print(f"plant alone (same process, the run's commands): {reference:.1f} µs per period; "
          f"in the bench: {table['new']['plant']:.1f} µs")
    print(f"wrapper cost {cost:.0f} ns a call; every row is its best over {repeat} run(s), "
          "'rest' and the total from the best loop")
    periods = results["new"][2]
    frames = results["new"][0].calls["bus log writing"]
    print(f"\nthe changed parts on the run's own inputs, old and new interleaved, best of 15 "
          f"({CAPTURE} items; {frames / periods:.2f} frames a period)")
    print(f"{'':<26} {'old ns':>8} {'new ns':>8} {'new/old':>7}   {'saved µs/period':>15}")
    for part, (o, n, per_period) in compared.items():
        items = per_period if per_period is not None else frames / periods
        unit = "a period" if per_period is not None else "a frame"
        print(f"{part:<26} {o:8.0f} {n:8.0f} {n / o:7.2f}   {(o - n) * items / 1e3:15.1f}"
              f"   ({unit})")
    return 0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=2, help="runs per variant (best is kept)")
    ap.add_argument("--profile", action="store_true",
                    help="print where a period's time goes, old beside new frame path")
    ap.add_argument("--rerun", choices=("off", "save"), default="off",
                    help="with --profile: the Rerun sink of the profiled runs")
    opts = ap.parse_args()
    if opts.profile:
        return profile(opts.rerun, opts.repeat)
    best: dict[str, dict] = {}
    variants = [(f"{path} rerun {sink}", path == "old", sink)
                for sink in ("off", "save") for path in ("old", "new")]
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(opts.repeat):
            # interleaved, so that a change in machine load hits every variant
            for label, old, sink in variants:
                timing = run_variant(old, sink, Path(tmp) / f"{label.replace(' ', '-')}-{i}")
                if label not in best or timing["wall_time_s"] < best[label]["wall_time_s"]:
                    best[label] = timing
    sys.stdout.flush()
    print("\npaper-test2, lockstep, virtual bus, both nodes in one process (best of "
          f"{opts.repeat})")
    print(f"{'variant':<18} {'simulated':>10} {'wall':>8} {'real-time factor':>17}")
    for label, timing in best.items():
        print(f"{label:<18} {timing['sim_time_s']:>9.2f}s {timing['wall_time_s']:>7.2f}s "
              f"{timing['real_time_factor']:>16.1f}x")
    for path in ("old", "new"):
        off = best[f"{path} rerun off"]["wall_time_s"]
        on = best[f"{path} rerun save"]["wall_time_s"]
        print(f"{path}: Rerun saving to a file costs {100 * (on - off) / off:+.0f} % wall time")
    new, old = best["new rerun off"]["wall_time_s"], best["old rerun off"]["wall_time_s"]
    print(f"new frame path, rerun off: {old / new:.2f}x the old one's speed")
    return 0


if __name__ == "__main__":
    sys.exit(main())
