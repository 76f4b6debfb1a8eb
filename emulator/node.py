"""The plant node: the emulator's side of the bus, in lockstep or in real time.

:class:`PlantNode` is the period logic without a bus: it packs the frames of
period k (feedback with the scenario's faults, the bench set-points, the
lockstep ``SimSync`` marker), takes the ECU's command frames and integrates
the plant to k+1. :func:`run_lockstep` and :func:`run_realtime` move those
frames over any python-can bus. ``drive-emulator run`` is this node on its
own; ``drive-emulator bench`` (emulator/bench.py) adds the ECU and the outputs.

Lockstep protocol over a bus (docs/architecture.md): the emulator sends
EncoderFeedback, PhaseCurrents, every 10th period BenchSetpoint, then SimSync(k);
the ECU steps on SimSync and answers with its status frames and, last,
DriveCommand and DriveFrame of period k; the emulator integrates once the
period's checked DriveFrame is in (with the last good command held if the
DriveCommand failed its checks; a DriveFrame that fails them does not close
the period, so the plant waits on and, if no good one comes, times out).
Before period 0 the emulator waits for the ECU's
first frame (it sends EcuStatus when it starts), so that no frame is sent to
an ECU that is not listening yet.

Whom the plant listens to (docs/safety.md): the start-up frame is the first
EcuStatus that passes its E2E check, not the first frame on the bus; a period
closes only on a DriveFrame that passes its E2E check and, in lockstep, follows
the previous period's by exactly one alive-counter step. Every other frame is
counted, by class, in :class:`CommandStats` and otherwise ignored. Frames that
show someone else on the drive's identifiers -- a command frame that fails its
check, a command that is not this period's (repeated, out of sequence, a
second one), a frame on an identifier only the plant sends -- also make
:attr:`CommandStats.corrupted` true: the bench then reports the run as
invalid, never as completed.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, NamedTuple

import can

from dbc import WireContract
from dbc.e2e import COUNTER_MODULUS
from emulator import fault_injection as _fi
from emulator.fault_injection import FaultInjector
from emulator.plant import DrivePlant, Measurements, TruthSample
from emulator.power_stage import CurrentCommand
from emulator.scenario import Scenario

if TYPE_CHECKING:
    from dbc.rt_options import RtOptions
    from emulator.rt_timing import TimingRecorder


#: BenchSetpoint cycle, in control periods (GenMsgCycleTime 10 ms at Ts = 1 ms)
SETPOINT_EVERY = 10
#: Frames the plant classifies a period. The ECU's answer is at most 5 frames;
#: beyond this, frames that are not on a command identifier are counted as
#: ``ignored["overflow"]`` without a look at them, so a flood costs one
#: counter a frame. Command-identifier frames are still checked: the period's
#: DriveFrame must be found among them.
MAX_FRAMES_PER_PERIOD = 64
#: Operator frames (BenchControl, BenchFault) still taken in a period beyond
#: MAX_FRAMES_PER_PERIOD: a plant that falls behind its period reads a backlog
#: of the ECU's status frames, and an operator's request behind it must not be
#: dropped unread; beyond these few, a flood on the operator's identifiers is
#: counted as overflow like any other.
MAX_OPERATOR_FRAMES_PER_PERIOD = 4

_CONTROLLER_MODES = {"FTC": 0, "FORCE_K1": 1, "FORCE_K2": 2}


class LockstepTimeout(TimeoutError):
    """The ECU did not answer within the configured time."""


class EcuStartupTimeout(LockstepTimeout):
    """The ECU did not send its start-up frame within the start-up wait."""


class PlantNotFinite(ArithmeticError):
    """The plant's state stopped being finite (parameters or loads outside the model's range)."""


@dataclass
class CommandStats:
    """What the plant node saw of the ECU's command frames.

    Attributes
    ----------
    received : int
        Command frames that passed the checks.
    rejected : dict
        Command frames dropped, by :class:`dbc.FrameStatus` name.
    held : int
        Periods integrated with the previous command held (a command frame
        of the period missing or rejected).
    late : int
        Realtime only: periods whose command did not arrive by the period end.
    overruns : int
        Realtime only: periods whose own computation overran the period.
    out_of_period : int
        Command frames that passed their E2E check but are not the command of
        the period: in lockstep one whose alive counter is not the previous
        period's plus one (a replay, a foreign sender), or a second
        DriveCommand/DriveFrame in one period. Dropped.
    foreign_own_id : int
        Frames on an identifier only the plant sends (EncoderFeedback,
        PhaseCurrents, BenchSetpoint, SimSync): another transmitter on the
        bus. Ignored.
    ignored : dict
        Frames ignored, by class: ``fd`` (CAN FD), ``extended``, ``remote``,
        ``error``, ``unknown_id`` (not a drive message), ``before_start``
        (anything before the ECU's checked start-up frame), ``overflow``
        (beyond :data:`MAX_FRAMES_PER_PERIOD` in a period, not classified).
    """

    received: int = 0
    rejected: dict[str, int] = field(default_factory=dict)
    held: int = 0
    late: int = 0
    overruns: int = 0
    out_of_period: int = 0
    foreign_own_id: int = 0
    ignored: dict[str, int] = field(default_factory=dict)

    @property
    def corrupted(self) -> bool:
        """Someone else was on the drive's identifiers: the run's result cannot be trusted."""
        return bool(self.out_of_period or self.foreign_own_id or sum(self.rejected.values()))

    def ignore(self, kind: str) -> None:
        """Count one ignored frame of class *kind*."""
        self.ignored[kind] = self.ignored.get(kind, 0) + 1

    def as_dict(self) -> dict:
        """The counts for report.json (``corrupted`` included)."""
        return {"received": self.received, "rejected": dict(self.rejected), "held": self.held,
                "late": self.late, "overruns": self.overruns,
                "out_of_period": self.out_of_period, "foreign_own_id": self.foreign_own_id,
                "ignored": dict(self.ignored), "corrupted": self.corrupted}


class PlantNode:
    """Period logic of the emulator, independent of how frames travel.

    Parameters
    ----------
    scenario : Scenario
        The run.
    contract : dbc.WireContract
        The wire contract.
    max_delta_counter : int
        Largest alive-counter jump accepted on the command frames.
    plant : DrivePlant, optional
        The plant to run (default ``scenario.plant()``); tests pass one built
        with other integration settings.
    """

    def __init__(self, scenario: Scenario, contract: WireContract, max_delta_counter: int = 2,
                 plant: DrivePlant | None = None) -> None:
        self.scenario = scenario
        self.contract = contract
        self.plant: DrivePlant = plant if plant is not None else scenario.plant()
        self.injector = FaultInjector.from_scenario(scenario, contract)
        from emulator.control import PlantControl

        # the operator's requests (BenchControl, BenchFault): docs/live-bench.md
        self.control = PlantControl(scenario, contract, self.injector)
        self._control_ids = self.control.ids
        self.rx = contract.receiver(max_delta_counter=max_delta_counter)
        self._setpoint_tx = contract.transmitter("BenchSetpoint")
        self._sync_tx = contract.transmitter("SimSync")
        self._sync_pack = None  # its compiled packer, made on first use
        self._ids = {contract.frame_id(n): n for n in ("DriveCommand", "DriveFrame")}
        # identifiers only this node transmits: one received is another sender
        self._own_ids = frozenset(contract.frame_id(n) for n in contract.sent_by("EMULATOR")
                                  ) | {contract.frame_id("BenchSetpoint")}
        # the ECU's other frames (status, FDI, diagnostics) are for the bench
        self._ecu_ids = frozenset(contract.frame_id(n) for n in contract.sent_by("ECU"))
        self._startup_rx = contract.receiver(names=("EcuStatus",))
        self._startup_rx_id = contract.frame_id("EcuStatus")
        # lockstep: each command message's alive counter at period 0
        self._counter_base: dict[str, int] = {}
        self._seen = 0  # frames taken this period
        self._seen_operator = 0  # of them, operator frames
        self.k = 0
        self.n_periods = scenario.period_count
        self.command = CurrentCommand(enable=False)
        self.stats = CommandStats()
        self.measurements: Measurements | None = None
        self._cmd: dict[str, float] | None = None
        self._frame: dict[str, float] | None = None
        self.torque_ref = math.nan
        self.flux_ref_cmd = math.nan

    @property
    def t(self) -> float:
        """Scenario time of the present period, s."""
        return self.scenario.time_of(self.k)

    @property
    def done(self) -> bool:
        return self.k >= self.n_periods

    def outgoing(self) -> list[can.Message]:
        """The frames of period k: feedback (faults applied) and set-points."""
        t = self.t
        # what the operator asked for in the previous period acts from this one
        if self.control.has_pending:
            self.control.apply(self.k, t)
        self.measurements = self.plant.sample()
        frames = self.injector.frames(self.k, t, self.measurements)
        if self.k % SETPOINT_EVERY == 0:
            frames.append(self.setpoint_frame(t))
        return frames

    def setpoint_frame(self, t: float) -> can.Message:
        """BenchSetpoint at time *t*: the scenario's set-points (the node plays BENCH).

        An operator's override (``self.control``: BenchControl) replaces the
        scenario's speed, flux or enable from the period it was applied in.
        """
        sp = self.scenario.setpoints
        ctl = self.control
        return self._setpoint_tx.pack({
            "SpeedRef": sp.speed_ref_at(t) if ctl.speed_ref is None else ctl.speed_ref,
            "FluxRef": sp.flux_ref if ctl.flux_ref is None else ctl.flux_ref,
            "Enable": 1 if ctl.enable is None else int(ctl.enable),
            "ResetSafeState": ctl.reset_bit(),
            "ControllerMode": _CONTROLLER_MODES[sp.controller_mode],
            "FdiEnable": int(sp.fdi_enable),
        }, timestamp=t)

    def sync_frame(self) -> can.Message:
        """SimSync(k): lockstep marker that period k's frames are all sent."""
        if _fi.COMPILED_FRAMES:
            pack = self._sync_pack
            if pack is None:
                pack = self._sync_pack = self._sync_tx.compiled(("Period",))
            return pack(self.k, self.t)
        return self._sync_tx.pack({"Period": self.k}, timestamp=self.t)

    def accept(self, msg: can.Message, strict: bool = False) -> bool:
        """Take one received frame; True once the period's DriveFrame is in.

        Only a DriveFrame that passes its E2E check closes the period (a
        rejected or foreign one no longer does: 20 foreign frames on its
        identifier used to close 20 periods early). With *strict* (lockstep)
        a command must also be the period's own: its alive counter exactly
        one step after the previous period's, and at most one DriveCommand
        and one DriveFrame a period.
        """
        stats = self.stats
        self._seen += 1
        if self._seen > MAX_FRAMES_PER_PERIOD and msg.arbitration_id not in self._ids and (
                msg.arbitration_id not in self._control_ids
                or self._seen_operator >= MAX_OPERATOR_FRAMES_PER_PERIOD):
            stats.ignore("overflow")
            return False
        kind = _frame_kind(msg)
        if kind is not None:
            stats.ignore(kind)  # CAN FD, extended, remote, error: never a drive frame
            return False
        arb = msg.arbitration_id
        name = self._ids.get(arb)
        if name is None:
            if arb in self._control_ids:
                self._seen_operator += 1
                self.control.take(msg, self.k)  # checked there, applied next period
            elif arb in self._own_ids:
                stats.foreign_own_id += 1
            elif arb not in self._ecu_ids:
                stats.ignore("unknown_id")
            return False  # other ECU traffic (status frames) is for the bench, not the plant
        res = self.rx.check(msg)
        if not res.usable:
            if not strict and res.status.name in ("WRONG_SEQUENCE", "REPEATED"):
                # Realtime: a plant that falls behind loses frames in its own
                # socket queue, and the receiver then refuses up to 14 frames
                # until the counter is back in its window (P01 does not
                # resynchronise). That gap is the plant's own loss, not a frame
                # that is not the ECU's: counted, the command held, the run not
                # invalid. A CRC, length or foreign-identifier failure still is.
                stats.ignore("sequence_gap")
                return False
            key = res.status.name
            stats.rejected[key] = stats.rejected.get(key, 0) + 1
            return False
        if strict:
            # The ECU's alive counter advances by one every period: the command
            # of period k carries (c0 + k) mod 15, c0 taken from the first
            # command. In realtime a late command and the next one may share a
            # period: there the latest is taken, as before.
            counter = int(res.values["Counter"])
            base = self._counter_base.setdefault(name, (counter - self.k) % COUNTER_MODULUS)
            if ((self._cmd if name == "DriveCommand" else self._frame) is not None
                    or counter != (base + self.k) % COUNTER_MODULUS):
                stats.out_of_period += 1
                return False
        stats.received += 1
        if name == "DriveCommand":
            self._cmd = res.values
            return False
        self._frame = res.values
        return True

    def startup_frame(self, msg: can.Message) -> bool:
        """True if *msg* is the ECU's start-up frame: an EcuStatus passing its E2E check."""
        if _frame_kind(msg) is None and msg.arbitration_id == self._startup_rx_id:
            if self._startup_rx.check(msg).usable:
                return True
        if msg.arbitration_id in self._own_ids and _frame_kind(msg) is None:
            self.stats.foreign_own_id += 1
        else:
            self.stats.ignore("before_start")
        return False

    def advance(self) -> TruthSample:
        """Integrate to the next period with the command of this one (last good held)."""
        cmd, frame = self._cmd, self._frame
        if cmd is not None and frame is not None:
            self.command = CurrentCommand(
                isd_ref=cmd["IsdRef"], isq_ref=cmd["IsqRef"], theta=cmd["Theta"],
                omega_frame=frame["OmegaFrame"], enable=bool(cmd["Enable"]),
            )
            self.torque_ref = frame["TorqueRef"]
            self.flux_ref_cmd = frame["FluxRef"]
        else:
            self.stats.held += 1
            # hold the frame rotating: the reference keeps turning at the last rate
            c = self.command
            self.command = CurrentCommand(
                c.isd_ref, c.isq_ref,
                (c.theta + c.omega_frame * self.scenario.control_period) % (2 * math.pi),
                c.omega_frame, c.enable,
            )
        self._cmd = self._frame = None
        self._seen = self._seen_operator = 0
        truth = self.plant.advance(self.command)
        # one sum, so that the check costs one call a period: NaN or inf in any
        # term makes it non-finite (inf - inf is NaN)
        if not math.isfinite(truth.speed + truth.theta_mech + truth.torque + truth.flux
                             + truth.isd + truth.isq):
            raise PlantNotFinite(
                f"plant state not finite at t = {truth.t:.4f} s (period {self.k}): speed "
                f"{truth.speed:.4g} rad/s, torque {truth.torque:.4g} N·m, flux {truth.flux:.4g} "
                "Wb; the scenario drives the model outside its range (motor parameters, load)")
        self.k += 1
        return truth

    def no_command(self) -> None:
        """Realtime: the period ended without a complete command."""
        self.stats.late += 1


def _frame_kind(msg: can.Message) -> str | None:
    """The class of a frame no drive message can be (None for a classic data frame)."""
    if msg.is_error_frame:
        return "error"
    if msg.is_remote_frame:
        return "remote"
    if msg.is_fd:
        return "fd"
    if msg.is_extended_id:
        return "extended"
    return None


class PeriodRecord(NamedTuple):
    """What one period produced, for the bench's trace and logs (a NamedTuple: built every period)."""

    k: int
    t: float
    sent: list[can.Message]
    received: list[can.Message]
    measurements: Measurements
    truth: TruthSample
    j: float
    f_v: float
    #: bit mask of the operator's runtime fault slots acting in the period (bit N: slot N)
    runtime_faults: int = 0


#: ``on_frame(msg, t, is_rx)``: every frame sent (is_rx False) or received, with its period's time
FrameSink = Callable[[can.Message, float, bool], None]


def run_lockstep(
    node: PlantNode,
    bus: can.BusABC,
    *,
    ecu_service: Callable[[], None] | None = None,
    on_period: Callable[[PeriodRecord], None] | None = None,
    on_frame: FrameSink | None = None,
    timeout: float = 2.0,
    startup_timeout: float = 60.0,
    send_sync: bool = True,
    should_stop: Callable[[], bool] | None = None,
    before_period: Callable[[int, float], None] | None = None,
) -> None:
    """Run *node* to the end of its scenario in lockstep over *bus*.

    Parameters
    ----------
    node : PlantNode
        The plant node.
    bus : can.BusABC
        The bus the ECU listens on.
    ecu_service : callable, optional
        In-process ECU: called after the period's frames are sent, so that
        the ECU can drain its own bus and answer (one process, virtual bus).
        ``None`` for an ECU in another process; then the node first waits up
        to *startup_timeout* for the ECU's first frame.
    on_period : callable, optional
        Called with a :class:`PeriodRecord` after each period.
    on_frame : callable, optional
        Called with every frame sent or received and its simulated time.
    timeout : float
        Wall-clock seconds to wait for the ECU's command of a period.
    send_sync : bool
        Send SimSync after each period's frames (needed over a real bus).
    should_stop : callable, optional
        Polled once per period; True ends the run early (Ctrl-C, a child died).
    before_period : callable, optional
        Called with ``(k, t)`` before period k's frames are made: the bench's
        in-process control hook puts the operator's frames on the bus there
        (the plant reads them in period k and applies them from k + 1).

    Raises
    ------
    LockstepTimeout
        The ECU did not answer in time; the records up to the last period are
        already delivered to *on_period*.
    """
    if ecu_service is None:
        if not _wait_for_ecu(node, bus, startup_timeout, on_frame, node.t, should_stop):
            return
    while not node.done:
        if should_stop is not None and should_stop():
            return
        t = node.t
        if before_period is not None:
            before_period(node.k, t)
        sent = node.outgoing()
        if send_sync:
            sent.append(node.sync_frame())
        for msg in sent:
            bus.send(msg)
            if on_frame is not None:
                on_frame(msg, t, False)
        if ecu_service is not None:
            ecu_service()
        received: list[can.Message] = []
        deadline = time.monotonic() + timeout
        while True:
            remaining = deadline - time.monotonic()
            msg = bus.recv(timeout=max(remaining, 0.0))
            if msg is None:
                raise LockstepTimeout(
                    f"the ECU did not answer period {node.k} (t = {t:.3f} s) within {timeout:g} s"
                )
            received.append(msg)
            if on_frame is not None:
                on_frame(msg, t, True)
            if node.accept(msg, strict=True):
                break
        measurements = node.measurements
        truth = node.advance()
        if on_period is not None:
            on_period(PeriodRecord(node.k - 1, t, sent, received, measurements, truth,
                                  *node.scenario.mechanics_at(t), node.control.active_slots(t)))


def _wait_for_ecu(node: PlantNode, bus: can.BusABC, timeout: float,
                  on_frame: FrameSink | None, t: float | None,
                  should_stop: Callable[[], bool] | None = None) -> bool:
    """Block until the ECU process shows up on the bus (its first EcuStatus).

    Only an EcuStatus that passes its E2E check counts; any other traffic
    already on the bus is logged and counted (``ignored["before_start"]``),
    so that a foreign frame cannot start the run before the ECU listens.
    Every frame goes to *on_frame* with time *t*, or with its own
    (wall-clock) timestamp when *t* is None (realtime). *should_stop* is
    polled about twice a second, so that an ECU process that dies while
    starting ends the wait at once; False is returned then.

    Raises
    ------
    EcuStartupTimeout
        No start-up frame from the ECU within *timeout* seconds.
    """
    deadline = time.monotonic() + timeout
    while True:
        if should_stop is not None and should_stop():
            return False
        remaining = deadline - time.monotonic()
        if remaining <= 0.0:
            raise EcuStartupTimeout(
                f"the ECU sent no start-up frame within {timeout:g} s of the start "
                "(--startup-timeout); on a slow machine or in an emulated guest give it longer")
        msg = bus.recv(timeout=min(remaining, 0.5))
        if msg is None:
            continue
        if on_frame is not None:
            on_frame(msg, msg.timestamp if t is None else t, True)
        if node.startup_frame(msg):
            return True


def run_realtime(
    node: PlantNode,
    bus: can.BusABC,
    *,
    on_period: Callable[[PeriodRecord], None] | None = None,
    on_frame: FrameSink | None = None,
    should_stop: Callable[[], bool] | None = None,
    startup_timeout: float | None = None,
    timing: TimingRecorder | None = None,
    rt: RtOptions | None = None,
) -> None:
    """Run *node* on the wall clock: one period per control period, latest command held.

    A command that has not arrived by the end of its period is counted as
    late (the previous one is held); a period whose own work overran the
    period is counted as an overrun and the schedule restarts from now
    rather than trying to catch up (which would bunch periods together).
    Frame timestamps are wall-clock time (as the bus gives them).

    With *startup_timeout* (s) the clock starts only once the ECU has sent its
    first frame (an ECU in another process takes a while to start; without
    the wait the scenario's first periods would run with no ECU at all).

    *timing* (an :class:`emulator.rt_timing.TimingRecorder`) gets five
    timestamps a period from the loop's clock (planned and actual start,
    PhaseCurrents sent, DriveFrame taken, own work done);
    :func:`emulator.rt_timing.summarise` makes the report's figures of them.
    *rt* (:class:`dbc.rt_options.RtOptions`): SCHED_FIFO priority, CPU
    and the GC frozen for the loop only (after the start-up wait), and the
    last ``busy_wait_us`` of each wait spent polling the bus.

    Raises
    ------
    LockstepTimeout
        No frame from the ECU within *startup_timeout*.
    dbc.rt_options.RtSetupError
        The OS refused an option of *rt*.
    """
    if startup_timeout is not None:
        if not _wait_for_ecu(node, bus, startup_timeout, on_frame, None, should_stop):
            return
    from dbc.rt_options import RtOptions, applied

    rt = rt if rt is not None else RtOptions()
    with applied(rt):
        _realtime_loop(node, bus, on_period, on_frame, should_stop, timing,
                       rt.busy_wait_us * 1e-6)


def _realtime_loop(node: PlantNode, bus: can.BusABC, on_period, on_frame, should_stop,
                   timing: TimingRecorder | None, busy_wait: float) -> None:
    """The loop of :func:`run_realtime` (*busy_wait* in s)."""
    Ts = node.scenario.control_period
    phase_id = node.contract.frame_id("PhaseCurrents")
    nan = math.nan
    if timing is not None:
        planned_, start_, sent_, received_, done_ = (
            timing.planned.append, timing.start.append, timing.sent.append,
            timing.received.append, timing.done.append)
    next_start = time.monotonic()
    while not node.done:
        if should_stop is not None and should_stop():
            return
        start = time.monotonic()
        t = node.t
        sent = node.outgoing()
        sent_at = nan
        for msg in sent:
            bus.send(msg)
            if msg.arbitration_id == phase_id:
                sent_at = time.monotonic()  # the ECU steps on this frame
            if on_frame is not None:
                on_frame(msg, time.time(), False)
        end = next_start + Ts
        # The period's own work (the previous integration, this feedback and
        # its sends) ran past the period's end before any waiting began.
        done = time.monotonic()
        overrun = done > end
        received_at = nan
        received: list[can.Message] = []
        complete = False
        late_reads = 0
        while True:
            now = time.monotonic()
            remaining = end - now
            if remaining > busy_wait:
                msg = bus.recv(timeout=remaining - busy_wait)
            elif remaining > 0.0:
                # the last busy_wait of the period: poll, so that the next
                # period starts without the OS's wake-up latency
                msg = bus.recv(timeout=0.0)
            elif complete or late_reads >= MAX_FRAMES_PER_PERIOD:
                break
            else:
                # Overrun: what has already arrived is still taken, without
                # waiting and at most MAX_FRAMES_PER_PERIOD frames, so that a
                # plant that cannot keep up applies late commands instead of
                # never reading the bus, and cannot be kept here by a stream of
                # frames. (A bound in time, "one more period", read nothing at
                # all once a period's own work took longer than two periods,
                # as in an emulated guest: the plant never took a command.)
                late_reads += 1
                msg = bus.recv(timeout=0.0)
            if msg is None:
                if busy_wait > 0.0 and time.monotonic() < end:
                    continue  # woke for the poll phase, or polled nothing yet
                break
            received.append(msg)
            if on_frame is not None:
                on_frame(msg, msg.timestamp, True)
            if node.accept(msg):
                complete = True
                received_at = time.monotonic()
        if not complete:
            node.no_command()
        if timing is not None:
            planned_(next_start)
            start_(start)
            sent_(sent_at)
            received_(received_at)
            done_(done)
        measurements = node.measurements
        truth = node.advance()
        if on_period is not None:
            on_period(PeriodRecord(node.k - 1, t, sent, received, measurements, truth,
                                  *node.scenario.mechanics_at(t), node.control.active_slots(t)))
        if overrun:
            node.stats.overruns += 1
            next_start = time.monotonic()
        else:
            # Fixed schedule: the next period starts at this one's end however
            # late the wait woke up (checking "now > end" here instead counted
            # every period as an overrun and let the periods drift long).
            next_start = end


# --- command line ----------------------------------------------------------

#: ``drive-emulator run --check-ecu`` exit status when the ECU violated the contract
EXIT_ECU_CHECK = 3
#: default ``--check-seconds``: a short run, 1 s of the scenario from its first period
CHECK_SECONDS = 1.0


def _check_options(args) -> str | None:
    """Why the ``--check-*`` options are refused (one line), or None."""
    check = getattr(args, "check_ecu", False)
    for opt, value in (("--check-seconds", args.check_seconds),
                       ("--check-deadline", args.check_deadline)):
        if value is None:
            continue
        if not check:
            return f"drive-emulator: {opt} needs --check-ecu"
        if not 0.0 < value < math.inf:
            return f"drive-emulator: {opt} must be a finite number of seconds > 0, got {value}"
    return None


def _checked_frames(node: PlantNode, checker, trigger_id: int, clock=time.monotonic):
    """The run loop's ``on_frame`` that feeds *checker*: received frames, and each trigger sent."""

    def on_frame(msg: can.Message, _t: float, is_rx: bool) -> None:
        now = clock()
        if is_rx:
            checker.frame(msg, now)
        elif msg.arbitration_id == trigger_id and not msg.is_extended_id:
            checker.trigger(node.k, node.t, now)

    return on_frame

def add_arguments(parser) -> None:
    parser.add_argument("--bus", required=True, help="bus spec INTERFACE:CHANNEL[,key=value...]")
    parser.add_argument("--scenario", required=True, help="scenario name or TOML file")
    parser.add_argument("--mode", choices=("lockstep", "realtime"), default="lockstep")
    parser.add_argument("--timeout", type=float, default=2.0,
                        help="lockstep: seconds to wait for the ECU's command of a period")
    parser.add_argument("--startup-timeout", type=float, default=60.0,
                        help="seconds to wait for the ECU's first frame before the run starts")
    parser.add_argument("--trace", help="write the truth trace to this parquet file")
    parser.add_argument("--check-ecu", action="store_true",
                        help="classify every frame the ECU sends (E2E, length, range, "
                             "identifier, counter, response time, missing commands), print "
                             f"the table at the end and exit {EXIT_ECU_CHECK} on any violation "
                             "(docs/connect-an-ecu.md)")
    parser.add_argument("--check-seconds", type=float, default=None, metavar="S",
                        help=f"with --check-ecu: run only the first S seconds of the scenario "
                             f"(from its first period; default {CHECK_SECONDS:g})")
    parser.add_argument("--check-deadline", type=float, default=None, metavar="S",
                        help="with --check-ecu: response deadline in s (default: the contract's, "
                             "the command's GenMsgCycleTime, 1 ms)")
    from dbc.rt_options import add_arguments as add_rt_arguments

    add_rt_arguments(parser)


def main(args) -> int:
    import sys

    from dbc import BusSpecError, load_contract
    from dbc.busspec import open_bus
    from emulator.scenario import ScenarioError, load_scenario
    from emulator.trace import join_columns, write_parquet

    contract = load_contract()
    try:
        scenario = load_scenario(args.scenario, contract)
    except ScenarioError as exc:
        print(f"drive-emulator: {exc}", file=sys.stderr)
        return 2
    from dbc import rt_options

    rt, refused = rt_options.checked_or_message(args, "drive-emulator")
    refused = refused or _check_options(args)
    if refused:
        print(refused, file=sys.stderr)
        return 2
    try:
        bus = open_bus(args.bus)
    except BusSpecError as exc:
        print(f"drive-emulator: {exc}", file=sys.stderr)
        return 2
    from emulator.rt_timing import TimingRecorder

    timing = TimingRecorder()
    node = PlantNode(scenario, contract)
    checker = on_frame = None
    if getattr(args, "check_ecu", False):
        from emulator.ecu_check import EcuChecker

        seconds = CHECK_SECONDS if args.check_seconds is None else args.check_seconds
        node.n_periods = min(node.n_periods,
                             max(1, round(seconds / scenario.control_period)))
        checker = EcuChecker(contract, args.check_deadline, t0=scenario.time_of(0))
        # the frame the ECU steps on: SimSync in lockstep, PhaseCurrents in realtime
        trigger = "SimSync" if args.mode == "lockstep" else "PhaseCurrents"
        on_frame = _checked_frames(node, checker, contract.frame_id(trigger))
    rows: list[dict] = []

    def record(rec: PeriodRecord) -> None:
        rows.append(truth_row(rec))

    import signal

    stop = {"flag": False}
    previous = signal.signal(signal.SIGTERM, lambda *_: stop.update(flag=True))
    status = 0
    # the bus is open: from here on a start-up frame is heard (a user or a test
    # driving the plant by hand waits for this line before sending it)
    print(f"drive-emulator: {args.mode} on {args.bus}, waiting up to {args.startup_timeout:g} s "
          "for the ECU's start-up frame (EcuStatus)", file=sys.stderr, flush=True)
    try:
        if args.mode == "lockstep":
            run_lockstep(node, bus, on_period=record, timeout=args.timeout, on_frame=on_frame,
                         startup_timeout=args.startup_timeout, should_stop=lambda: stop["flag"])
        else:
            run_realtime(node, bus, on_period=record, should_stop=lambda: stop["flag"],
                         startup_timeout=args.startup_timeout, timing=timing, rt=rt,
                         on_frame=on_frame)
        if stop["flag"]:
            print(f"drive-emulator: stopped by SIGTERM at t = {node.t:.3f} s", file=sys.stderr)
            status = 143
    except LockstepTimeout as exc:
        print(f"drive-emulator: {exc}; trace kept up to t = {node.t:.3f} s", file=sys.stderr)
        status = 1
    except rt_options.RtSetupError as exc:
        print(f"drive-emulator: {exc}", file=sys.stderr)
        status = 2
    except KeyboardInterrupt:
        print("drive-emulator: interrupted", file=sys.stderr)
        status = 130
    finally:
        signal.signal(signal.SIGTERM, previous)
        bus.shutdown()
        if args.trace:
            # written whatever stopped the run: nothing already simulated is lost
            write_parquet(join_columns(rows, []), args.trace)
    print(f"drive-emulator: {node.k} periods, commands held {node.stats.held}, "
          f"rejected {node.stats.rejected or 0}, late {node.stats.late}, overruns {node.stats.overruns}")
    if args.mode == "realtime" and len(timing):
        from emulator.rt_timing import summarise, timing_line

        print(f"drive-emulator: {timing_line(summarise(timing.arrays(), scenario.control_period))}")
    if checker is not None:
        checker.finish()
        print(checker.table(), flush=True)
        if status == 0 and (checker.violations or not checker.started):
            status = EXIT_ECU_CHECK
    return status


#: names of the leading fields of a truth row (see :func:`truth_row`)
_ROW_HEAD = ("period", "t", "speed_wire", "j", "f_v")
#: trace names of the TruthSample fields where they differ (the truth's own t
#: is the period end; the power stage's references are after its current limit)
_TRUTH_NAMES = {"t": "t_end", "speed": "speed_true", "torque": "torque_true",
                "flux": "flux_true", "isd": "isd_true", "isq": "isq_true",
                "isd_ref": "isd_ref_ps", "isq_ref": "isq_ref_ps", "enabled": "enable_applied"}
#: truth columns the plant node contributes to the trace, in row order
TRUTH_COLUMNS = (_ROW_HEAD + tuple(_TRUTH_NAMES.get(f, f) for f in TruthSample._fields)
                 + ("runtime_faults",))


def truth_row(rec: PeriodRecord) -> tuple:
    """The trace row of the plant for one period (truth never goes on the bus).

    A plain tuple in :data:`TRUTH_COLUMNS` order: the bench keeps one per
    period, and a tuple costs a fraction of a dict. The row's ``t`` is the
    start of period k, when the measurements the ECU got for k were taken; the
    truth columns are the plant state at the end of period k (``t_end`` =
    t + Ts), the result of period k's command.
    """
    return (rec.k, rec.t, rec.measurements.encoder_speed, rec.j, rec.f_v) + rec.truth + (
        rec.runtime_faults,)
