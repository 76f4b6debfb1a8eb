"""The options realtime users reach for: SCHED_FIFO priority, CPU affinity, GC frozen, busy wait.

:class:`RtOptions` holds them; :func:`check` refuses what the operating
system would refuse (one line, :class:`RtSetupError`) before a run starts;
:func:`applied` sets the priority and the affinity of the calling process
for the realtime loop only and puts the previous ones back after it (the
outputs are then written at the ordinary priority, and a child process
started before the loop inherits nothing). The busy wait is the plant loop's own
business (``emulator.node.run_realtime``); the ECU (``drive-ecu run``) takes
the priority, the CPU and the GC (it steps on frames, not on a timer, so a
busy wait would change nothing there). Shared by both nodes, so it lives
beside the other shared helpers in ``dbc``. ``docs/live-bench.md``,
section "Realtime timing", says what each does and how it is measured.
"""

from __future__ import annotations

import contextlib
import gc
import os
from collections.abc import Iterator
from dataclasses import dataclass


class RtSetupError(RuntimeError):
    """The operating system refuses a realtime option (message: one line)."""


@dataclass(frozen=True)
class RtOptions:
    """Realtime options of one loop.

    Attributes
    ----------
    rt_priority : int or None
        SCHED_FIFO priority (1..99 on Linux); None: the ordinary scheduler.
    cpu : int or None
        The one CPU the loop runs on; None: wherever the OS puts it.
    busy_wait_us : float
        The last part of each period's wait is spent polling the bus instead of
        sleeping, us (0: sleep to the end); it trades a CPU for the OS's
        wake-up latency.
    gc_freeze : bool
        Collect once, freeze the heap and disable the cyclic garbage collector
        for the loop (re-enabled after it): no collection pause in a period.
    """

    rt_priority: int | None = None
    cpu: int | None = None
    busy_wait_us: float = 0.0
    gc_freeze: bool = False

    @property
    def active(self) -> bool:
        return (self.rt_priority is not None or self.cpu is not None or self.busy_wait_us > 0
                or self.gc_freeze)

    def as_dict(self) -> dict:
        """For report.json's ``timing.realtime.options``."""
        return {"rt_priority": self.rt_priority, "cpu": self.cpu,
                "busy_wait_us": self.busy_wait_us, "gc_freeze": self.gc_freeze}


def from_args(args) -> RtOptions:
    """The options of a parsed command line (see :func:`add_arguments`)."""
    return RtOptions(getattr(args, "rt_priority", None), getattr(args, "cpu", None),
                     float(getattr(args, "busy_wait_us", 0.0) or 0.0),
                     bool(getattr(args, "gc_freeze", False)))


def add_arguments(parser, who: str = "the plant's realtime loop", busy_wait: bool = True) -> None:
    """``--rt-priority``, ``--cpu``, ``--busy-wait-us`` (with *busy_wait*), ``--gc-freeze``."""
    g = parser.add_argument_group("realtime options (--mode realtime only)")
    g.add_argument("--rt-priority", type=int, metavar="N",
                   help=f"run {who} under SCHED_FIFO at priority N (needs CAP_SYS_NICE)")
    g.add_argument("--cpu", type=int, metavar="N", help=f"pin {who} to CPU N")
    if busy_wait:
        g.add_argument("--busy-wait-us", type=float, default=0.0, metavar="US",
                       help="poll instead of sleeping for the last US microseconds of each wait")
    g.add_argument("--gc-freeze", action="store_true",
                   help="freeze and disable Python's garbage collector during the loop")


def check(opts: RtOptions, mode: str = "realtime", prefix: str = "") -> None:
    """Refuse options the OS (or the mode) will not take; nothing stays changed.

    The priority is tried on this process and the previous policy put back at
    once: the capability is the kernel's to decide (CAP_SYS_NICE, or an
    RLIMIT_RTPRIO), and only trying tells.

    Raises
    ------
    RtSetupError
        One line naming the option (``--{prefix}cpu``...) and the reason.
    """
    # a negative or NaN busy wait is refused before anything else: `active`
    # compares it with 0, which NaN never passes, and the loop would run unpaced
    if opts.busy_wait_us < 0 or opts.busy_wait_us != opts.busy_wait_us or opts.busy_wait_us == float("inf"):
        raise RtSetupError(f"--busy-wait-us {opts.busy_wait_us:g}: must be a finite number >= 0")
    if not opts.active:
        return
    if mode != "realtime":
        raise RtSetupError("--rt-priority, --cpu, --busy-wait-us and --gc-freeze are for "
                           "--mode realtime (a lockstep run has no wall-clock schedule)")
    if opts.cpu is not None:
        _check_cpu(opts.cpu, prefix)
    if opts.rt_priority is not None:
        with _fifo(opts.rt_priority, prefix):
            pass


def _check_cpu(cpu: int, prefix: str = "") -> None:
    if not hasattr(os, "sched_getaffinity"):
        raise RtSetupError(f"--{prefix}cpu: this operating system has no CPU affinity (os.sched_setaffinity)")
    allowed = sorted(os.sched_getaffinity(0))
    if cpu not in allowed:
        raise RtSetupError(f"--{prefix}cpu {cpu}: no such CPU for this process (it may use CPUs "
                           f"{_ranges(allowed)})")


def _ranges(cpus: list[int]) -> str:
    parts: list[str] = []
    for c in cpus:
        if parts and parts[-1][1] == c - 1:
            parts[-1] = (parts[-1][0], c)
        else:
            parts.append((c, c))
    return ",".join(f"{a}" if a == b else f"{a}-{b}" for a, b in parts)


@contextlib.contextmanager
def _fifo(priority: int, prefix: str = "") -> Iterator[None]:
    """SCHED_FIFO at *priority* for the block, the previous policy and priority after it."""
    if not hasattr(os, "sched_setscheduler"):
        raise RtSetupError(f"--{prefix}rt-priority: this operating system has no SCHED_FIFO "
                           "(os.sched_setscheduler)")
    lo, hi = os.sched_get_priority_min(os.SCHED_FIFO), os.sched_get_priority_max(os.SCHED_FIFO)
    if not lo <= priority <= hi:
        raise RtSetupError(f"--{prefix}rt-priority {priority}: SCHED_FIFO priorities are {lo}..{hi}")
    policy, param = os.sched_getscheduler(0), os.sched_getparam(0)
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except PermissionError:
        raise RtSetupError(
            f"--{prefix}rt-priority {priority}: the OS refuses SCHED_FIFO to this process (it needs "
            "CAP_SYS_NICE or an RLIMIT_RTPRIO of at least the priority: run as root, "
            "`setcap cap_sys_nice+ep` on the interpreter, or raise rtprio in "
            "/etc/security/limits.conf)") from None
    except OSError as exc:
        raise RtSetupError(f"--{prefix}rt-priority {priority}: the OS refuses SCHED_FIFO: "
                           f"{exc.strerror or exc}") from None
    try:
        yield
    finally:
        os.sched_setscheduler(0, policy, param)


@contextlib.contextmanager
def applied(opts: RtOptions) -> Iterator[None]:
    """Priority, affinity and GC of *opts* for the block; the previous ones after it.

    Raises
    ------
    RtSetupError
        The OS refuses an option (see :func:`check`, which the commands call
        before the run so that this is not the first to find out).
    """
    stack = contextlib.ExitStack()
    with stack:
        if opts.cpu is not None:
            _check_cpu(opts.cpu)
            before = os.sched_getaffinity(0)
            try:
                os.sched_setaffinity(0, {opts.cpu})
            except OSError as exc:
                raise RtSetupError(f"--cpu {opts.cpu}: the OS refuses the affinity: "
                                   f"{exc.strerror or exc}") from None
            stack.callback(os.sched_setaffinity, 0, before)
        if opts.rt_priority is not None:
            stack.enter_context(_fifo(opts.rt_priority))
        if opts.gc_freeze:
            was_enabled = gc.isenabled()
            # what exists now is never looked at again; the loop's own garbage
            # is freed by reference counting (its records hold no cycles)
            gc.collect()
            gc.freeze()
            gc.disable()

            def _thaw() -> None:
                gc.unfreeze()
                if was_enabled:
                    gc.enable()

            stack.callback(_thaw)
        yield


def checked_or_message(args, prog: str) -> tuple[RtOptions | None, str | None]:
    """The node's options of *args* checked for ``args.mode``: ``(options, None)`` or ``(None, line)``.

    Both nodes call this before they open their bus or any sink, so that a
    refused option costs nothing to undo.
    """
    rt = from_args(args)
    try:
        check(rt, args.mode)
    except RtSetupError as exc:
        return None, f"{prog}: {exc}"
    return rt, None
