"""Realtime timing of the plant's loop: per-period timestamps in, figures out.

:class:`TimingRecorder` is what ``emulator.node.run_realtime`` fills, five
monotonic-clock timestamps a period (s):

``planned``
    when the period was scheduled to start (the previous period's end, or
    the moment the loop restarted its schedule after an overrun);
``start``
    when the loop actually began the period (before the feedback is made);
``sent``
    right after PhaseCurrents went on the bus (the ECU steps on it); NaN
    when a fault dropped it;
``received``
    when the period's checked DriveFrame was taken (it closes the period on
    the wire); NaN when none came in the period;
``done``
    when the period's own work (the previous integration, this feedback and
    its sends) was finished and the wait for the command began.

:func:`summarise` turns them into the report's figures, pure and without
the clock: start jitter ``start - planned``, ECU response time
``received - sent``, and per period the classification

* *overrun*: ``done > planned + Ts`` (the loop's own work did not fit in the
  period; the schedule then restarts from the period's end instead of
  catching up, so the run is slower than the wall clock);
* *missing*: no DriveFrame in the period (the previous command is held;
  this is :attr:`emulator.node.CommandStats.late`);
* *late*: a DriveFrame taken, but after the period's end ``planned + Ts``
  (only an overrun period reads after its end).

A run is *realtime-valid* when its overruns are at most
:data:`MAX_OVERRUN_FRACTION` of its periods: above that the plant did not
hold the period and the run's dynamics are not those of the drive on its
clock. :func:`timing_figure` draws the two histograms.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

#: largest fraction of overrun periods of a realtime-valid run
MAX_OVERRUN_FRACTION = 0.01
#: percentiles reported (p50, p99, p99.9) beside the maximum
PERCENTILES = (50.0, 99.0, 99.9)
#: why a lockstep run has no realtime timing block
LOCKSTEP_REASON = "lockstep run: the plant waits for the ECU every period, there is no wall-clock schedule"


@dataclass
class TimingRecorder:
    """The per-period timestamps of a realtime run (monotonic clock, s).

    Python lists: one ``append`` a timestamp is cheaper in the loop than a
    numpy element store. The loop appends one value to each list a period.
    """

    planned: list[float] = field(default_factory=list)
    start: list[float] = field(default_factory=list)
    sent: list[float] = field(default_factory=list)
    received: list[float] = field(default_factory=list)
    done: list[float] = field(default_factory=list)

    def __len__(self) -> int:
        # a period counts once all five stamps are in (a run stopped mid-period has fewer)
        return min(len(self.planned), len(self.start), len(self.sent), len(self.received),
                   len(self.done))

    def arrays(self) -> dict[str, np.ndarray]:
        """The complete periods' timestamps as float arrays of one length."""
        n = len(self)
        return {name: np.asarray(getattr(self, name)[:n], dtype=np.float64)
                for name in ("planned", "start", "sent", "received", "done")}


def per_period(stamps: Mapping[str, Sequence[float]], period: float) -> dict[str, np.ndarray]:
    """Per-period figures: jitter and response time (s), overrun, missing and late flags.

    Parameters
    ----------
    stamps : Mapping
        ``planned``, ``start``, ``sent``, ``received``, ``done`` (s, one clock),
        equal lengths; NaN in ``sent``/``received`` where there was none.
    period : float
        Control period Ts, s.

    Returns
    -------
    dict
        ``jitter`` (s), ``response`` (s, NaN where no frame), ``overrun``,
        ``missing``, ``late`` (bool arrays).
    """
    planned = np.asarray(stamps["planned"], dtype=np.float64)
    start = np.asarray(stamps["start"], dtype=np.float64)
    sent = np.asarray(stamps["sent"], dtype=np.float64)
    received = np.asarray(stamps["received"], dtype=np.float64)
    done = np.asarray(stamps["done"], dtype=np.float64)
    end = planned + period
    missing = np.isnan(received)
    with np.errstate(invalid="ignore"):
        late = ~missing & (received > end)
    return {"jitter": start - planned, "response": received - sent,
            "overrun": done > end, "missing": missing, "late": late}


def stats(x: np.ndarray) -> dict[str, Any]:
    """``n``, ``p50``, ``p99``, ``p99_9``, ``max`` and ``mean`` of the finite values of *x* (s).

    Percentiles by linear interpolation between order statistics (numpy's
    default); all ``None`` with ``n = 0``.
    """
    x = np.asarray(x, dtype=np.float64)
    x = x[np.isfinite(x)]
    keys = [f"p{p:g}".replace(".", "_") for p in PERCENTILES]
    if x.size == 0:
        return {"n": 0, **{k: None for k in keys}, "max": None, "mean": None}
    q = np.percentile(x, PERCENTILES)
    return {"n": int(x.size), **{k: float(v) for k, v in zip(keys, q)},
            "max": float(x.max()), "mean": float(x.mean())}


def summarise(stamps: Mapping[str, Sequence[float]], period: float, *,
              max_overrun_fraction: float = MAX_OVERRUN_FRACTION,
              options: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """The ``timing.realtime`` block of report.json.

    Parameters
    ----------
    stamps : Mapping
        As for :func:`per_period`.
    period : float
        Control period Ts, s.
    max_overrun_fraction : float
        Overrun fraction above which the run is not realtime-valid.
    options : Mapping, optional
        The realtime options the run used (priority, CPU, busy wait, GC),
        copied into the block.

    Returns
    -------
    dict
        JSON-serialisable; times in s.
    """
    f = per_period(stamps, period)
    n = int(len(f["jitter"]))
    overruns = int(np.count_nonzero(f["overrun"]))
    fraction = overruns / n if n else None
    valid = n > 0 and overruns <= max_overrun_fraction * n
    if n == 0:
        why = "no period ran"
    elif valid:
        why = (f"{overruns} overruns in {n} periods, within the limit of "
               f"{100 * max_overrun_fraction:g} %")
    else:
        why = (f"{overruns} overruns in {n} periods ({100 * fraction:.2f} %), above the limit of "
               f"{100 * max_overrun_fraction:g} %: the plant did not hold the period Ts = "
               f"{period * 1e3:g} ms; each overrun restarts the schedule from the period's end, "
               "so the run ran slower than the wall clock")
    return {
        "period_s": period,
        "periods": n,
        "start_jitter_s": stats(f["jitter"]),
        "response_s": stats(f["response"]),
        "overruns": overruns,
        "overrun_fraction": fraction,
        "missing_commands": int(np.count_nonzero(f["missing"])),
        "late_commands": int(np.count_nonzero(f["late"])),
        "max_overrun_fraction": max_overrun_fraction,
        "realtime_valid": bool(valid),
        "verdict": why,
        "options": dict(options or {}),
    }


def markdown(block: Mapping[str, Any] | None, reason: str | None = None) -> list[str]:
    """The report.md section "Realtime timing" (lines), times in microseconds."""
    md = ["## Realtime timing", ""]
    if block is None:
        md.append(f"none: {reason or LOCKSTEP_REASON}")
        return md
    md.append(f"**{'realtime-valid' if block['realtime_valid'] else 'not realtime-valid'}**: "
              f"{block['verdict']}.")
    md += ["", "| figure (us) | n | p50 | p99 | p99.9 | max |", "|---|---|---|---|---|---|"]
    for label, key in (("period start jitter", "start_jitter_s"),
                       ("ECU response (PhaseCurrents sent -> DriveFrame taken)", "response_s")):
        s = block[key]
        cells = [_us(s[k]) for k in ("p50", "p99", "p99_9", "max")]
        md.append(f"| {label} | {s['n']} | " + " | ".join(cells) + " |")
    n = block["periods"]
    md += ["", f"- periods: {n}; overruns {block['overruns']}, commands missing "
               f"{block['missing_commands']} (previous held), late {block['late_commands']} "
               "(taken after the period's end)"]
    opts = block.get("options") or {}
    if opts:
        md.append("- options: " + ", ".join(f"{k} {v}" for k, v in opts.items()))
    if block.get("figure"):
        md += ["", f"![timing]({block['figure']})"]
    return md


def _us(x: float | None) -> str:
    return "-" if x is None else f"{x * 1e6:.1f}"


def timing_figure(stamps: Mapping[str, Sequence[float]], period: float):
    """Histograms of the start jitter and the ECU response time (us, log counts).

    Returns
    -------
    matplotlib.figure.Figure
    """
    from matplotlib.figure import Figure

    f = per_period(stamps, period)
    fig = Figure(figsize=(9, 3.6), layout="constrained")
    axes = fig.subplots(1, 2)
    for ax, key, title in ((axes[0], "jitter", "period start jitter"),
                           (axes[1], "response", "ECU response time")):
        x = f[key][np.isfinite(f[key])] * 1e6
        if x.size:
            ax.hist(x, bins=min(100, max(10, int(math.sqrt(x.size)))), color="C0", log=True)
            for p, ls in zip(PERCENTILES, (":", "--", "-.")):
                ax.axvline(np.percentile(x, p), color="C3", ls=ls, lw=1, label=f"p{p:g}")
            ax.legend(fontsize=8)
        else:
            ax.text(0.5, 0.5, "no samples", ha="center", va="center", transform=ax.transAxes)
        ax.set_xlabel(f"{title} (us)")
        ax.set_ylabel("periods")
    axes[1].axvline(period * 1e6, color="k", lw=1)
    return fig


def timing_line(block: Mapping[str, Any]) -> str:
    """One line of the figures, for the commands' last lines (us)."""
    j, r = block["start_jitter_s"], block["response_s"]
    return (f"realtime timing: start jitter p50/p99/p99.9/max {_us(j['p50'])}/{_us(j['p99'])}/"
            f"{_us(j['p99_9'])}/{_us(j['max'])} us, ECU response {_us(r['p50'])}/{_us(r['p99'])}/"
            f"{_us(r['p99_9'])}/{_us(r['max'])} us; overruns {block['overruns']}, missing "
            f"{block['missing_commands']}, late {block['late_commands']} in {block['periods']} "
            f"periods: {'realtime-valid' if block['realtime_valid'] else 'NOT realtime-valid'}")
