"""``replay.png``: the recorded and the replayed ECU outputs over time, the first divergence marked.

A replay that fails says where the two first part (time, message, signal,
both values); the plot shows what happens around it and after. It is drawn
from the two logs themselves (the input and ``replay.log``), decoded with
the project DBC, so it shows what is on file, not the replay's own
bookkeeping.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

#: panels: (message, signal, axis label)
PANELS = (
    ("DriveCommand", "IsqRef", "i_sq ref (A)"),
    ("DriveCommand", "IsdRef", "i_sd ref (A)"),
    ("DriveFrame", "TorqueRef", "torque ref (N m)"),
    ("EcuStatus", "ActiveController", "active controller"),
)


def ecu_series(path: Path, contract, epoch: float) -> dict[str, Any]:
    """The ECU's frames in a log: per message, the times (s, ``ts - epoch``) and signal arrays.

    As for the replay, a standard frame with the identifier of a message
    the ECU sends is the ECU's.
    """
    import can

    ids = {contract.frame_id(n): n for n in contract.sent_by("ECU")}
    rows: dict[str, tuple[list, list]] = {n: ([], []) for n in ids.values()}
    with can.LogReader(str(path)) as reader:
        for msg in reader:
            name = ids.get(msg.arbitration_id)
            if name is None or msg.is_extended_id or len(msg.data) != 8:
                continue
            ts, data = rows[name]
            ts.append(msg.timestamp - epoch)
            data.append(bytes(msg.data))
    out = {}
    for name, (ts, data) in rows.items():
        if not ts:
            continue
        arr = np.frombuffer(b"".join(data), np.uint8).reshape(-1, 8)
        values, _ = contract.columns(name).unpack(arr)
        out[name] = (np.asarray(ts), values)
    return out


def write_replay_plot(path: Path, input_log: Path, replay_log: Path, contract, epoch: float,
                      first_divergence: dict | None) -> Path:
    """Draw ``replay.png`` at *path*; returns it."""
    from matplotlib.figure import Figure  # no pyplot: no process-wide figure state

    recorded = ecu_series(Path(input_log), contract, epoch)
    replayed = ecu_series(Path(replay_log), contract, epoch)
    fig = Figure(figsize=(10.0, 2.2 * (len(PANELS) + 1)), dpi=100, layout="constrained")
    axes = fig.subplots(len(PANELS) + 1, 1, sharex=True)
    t_div = first_divergence["t"] if first_divergence else None
    for ax, (message, signal, label) in zip(axes, PANELS):
        for series, name, style in ((recorded, "recorded", "-"), (replayed, "replayed", "--")):
            if message in series:
                t, values = series[message]
                ax.plot(t, values[signal], style, linewidth=0.8, label=name,
                        drawstyle="steps-post" if message == "EcuStatus" else "default")
        if t_div is not None:
            ax.axvline(t_div, color="tab:red", linewidth=0.8)
        ax.set_ylabel(label)
        ax.set_title(f"{message}.{signal}", fontsize=9, loc="left")
        ax.grid(True, linewidth=0.3)
        if message == "EcuStatus":
            ax.set_yticks([1, 2], ["K1", "K2"])
    # the difference, frame by frame, where both logs hold the same frames
    ax = axes[-1]
    drawn = False
    for message, signal, _ in PANELS[:3]:
        if message in recorded and message in replayed:
            (t_a, a), (t_b, b) = recorded[message], replayed[message]
            if len(t_a) == len(t_b):
                ax.plot(t_b, b[signal] - a[signal], linewidth=0.8, label=f"{message}.{signal}")
                drawn = True
    if t_div is not None:
        ax.axvline(t_div, color="tab:red", linewidth=0.8)
    ax.set_ylabel("replayed - recorded")
    ax.set_title("difference (same number of frames in both logs)", fontsize=9, loc="left")
    ax.grid(True, linewidth=0.3)
    if drawn:
        ax.legend(loc="best", fontsize=8)
    axes[0].legend(loc="best", fontsize=8)
    if first_divergence:
        fd = first_divergence
        where = f"{fd['message']}.{fd['signal']}" if fd["signal"] else fd["message"]
        fig.suptitle(f"first divergence at t = {fd['t']:.6f} s: {where} ({fd['detail']})",
                     fontsize=10, color="tab:red")
    else:
        fig.suptitle("recorded and replayed ECU frames agree", fontsize=10)
    axes[-1].set_xlabel("t (s)")
    fig.savefig(path)
    return path


__all__ = ["PANELS", "ecu_series", "write_replay_plot"]
