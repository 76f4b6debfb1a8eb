"""Replay of a lockstep bench log in columns: frame checks, packing and comparison over arrays.

The frame-by-frame replay (:func:`controller.replay.step_log`) runs
``EcuCore.step`` once per SimSync, which checks every received frame, packs
every sent frame and hands each to the comparison one ``can.Message`` at a
time; at five frames a period that per-frame work costs more than the
control law. Here a chunk of the log (a :class:`~controller.frame_table.FrameTable`)
goes through the same steps in a different order:

1. every received frame of the chunk is classified, length- and CRC-checked
   and decoded at once (:class:`dbc.columns.MessageColumns`); the alive
   counters go through the same :class:`~dbc.e2e.P01CheckState` as in the
   receiver, frame by frame, unless a vectorised test shows the common case
   (one frame per period, each counter one more than the last), whose
   outcome is known: every frame OK;
2. ``EcuCore.step_checked`` runs the control law once per SimSync on the
   checked values of the period (the same code as ``EcuCore.step`` after
   its frame checks);
3. the ECU's frames of all periods are packed at once
   (``Transmitter.pack_columns``: same bits, same alive-counter sequence);
4. recorded and replayed ECU frames are compared as arrays; only when
   anything differs (or the log ends inside a period) are the chunk's frames
   handed to the :class:`~controller.replay.Comparator` one by one, so that
   the report of a divergence is the frame-by-frame one.

The result is the frame-by-frame replay's, field for field: the tests run
both on clean and on damaged logs and compare the reports and replay.log
(``tests/controller/test_replay_columns.py``). ``drive-ecu replay`` takes this
path for candump logs with SimSync and no mapping; ``--stream`` forces the
other.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np

from controller.frame_table import DATA_WIDTH, FrameTable
from dbc.contract import FRAME_STATUS_OF_P01
from dbc.e2e import COUNTER_MAX, P01CheckState

from controller.core import (
    DIAGNOSTICS_EVERY,
    FEEDBACK,
    RECEIVED,
    SENT_ORDER,
    STATUS_EVERY,
    EcuSignals,
)

#: place of each ECU message inside a period
_RANK = {name: i for i, name in enumerate(SENT_ORDER)}
# Outcome of the checks before the alive-counter sequence (codes only; the
# receiver's precedence comes from the order _check writes them in).
_PASS, _COUNTER_15, _WRONG_CRC, _WRONG_LENGTH = -1, 3, 2, 1
_MODULUS = COUNTER_MAX + 1
#: BenchSetpoint signals as EcuCore.step_checked takes them
_SETPOINT = ("SpeedRef", "FluxRef", "Enable", "ControllerMode", "FdiEnable", "ResetSafeState")


class ColumnarStepper:
    """Feeds a lockstep log, chunk by chunk, through an ``EcuCore``.

    Parameters
    ----------
    core : controller.core.EcuCore
        Fresh core (no period stepped yet).
    contract : dbc.WireContract
    epoch : float
        Log timestamp of t = 0 (s).
    run : controller.replay.ReplayRun
        Filled in as the chunks go.
    comparator : controller.replay.Comparator
    out : text file or None
        ``replay.log`` (candump), written as python-can's writer writes it.
    channel : str or int
        Channel written in ``replay.log``.
    """

    def __init__(self, core, contract, epoch: float, run, comparator, out=None,
                 channel: Any = "replay") -> None:
        from dbc import FrameStatus

        self.core = core
        self.epoch = epoch
        self.run = run
        self.comparator = comparator
        self.out = out
        self.channel = f"can{channel}" if isinstance(channel, int) or (
            isinstance(channel, str) and channel.isdigit()) else channel
        self._first_ts: float | None = None  # python-can's writer clamps to the first stamp
        fid = contract.frame_id
        self._sync = fid("SimSync")
        self._ecu = {fid(n): n for n in contract.sent_by("ECU")}
        self._ecu_ids = np.array(sorted(self._ecu))
        self._known_ids = np.array(sorted(fid(n) for n in contract.message_names))
        # the operator's requests are for the plant: the core counts them apart
        # (EcuCore.operator_frames), not as unknown identifiers
        self._operator_ids = np.array(sorted(fid(n) for n in contract.sent_by("OPERATOR")))
        self._status_id = fid("EcuStatus")
        self._closing_id = fid("DriveFrame")
        self._inputs = tuple((name, fid(name), contract.columns(name)) for name in RECEIVED)
        self._input_ids = np.array(sorted(fid(n) for n in RECEIVED))
        # The alive-counter states live here, not in the core's receiver
        # (which this engine never calls; it keeps its initial state).
        max_delta = core.preset.safety.max_delta_counter
        self._p01 = {name: P01CheckState(max_delta) for name in RECEIVED
                     if contract.is_protected(name)}
        self._status = FrameStatus
        self._tx = {name: core.transmitter(name) for name in SENT_ORDER}
        self._fid = {n: i for i, n in self._ecu.items()}
        self._length = {n: contract.message(n).length for n in self._ecu.values()}
        self._carry: FrameTable | None = None
        self._carry_index = np.zeros(0, np.int64)
        self._answered = True

    # ------------------------------------------------------------------ chunks

    def feed(self, table: FrameTable, index: np.ndarray, final: bool) -> None:
        """Step the complete periods of *table* (frames in log order, *index* their numbers).

        The frames after the last SimSync that can still receive their
        period's answer are kept for the next call; with *final* every
        SimSync is stepped and the frames after the last one are counted as
        not stepped.
        """
        if self._carry is not None and len(self._carry):
            table = FrameTable.concat([self._carry, table])
            index = np.concatenate([self._carry_index, index])
        std = ~table.is_extended
        aid = table.arbitration_id
        sync = std & (aid == self._sync)
        ecu = std & np.isin(aid, self._ecu_ids)
        inp = ~sync & ~ecu
        csync = np.cumsum(sync)  # SimSyncs at or before each row
        syncs = np.flatnonzero(sync)
        if final:
            n_step = len(syncs)
            cut = len(table)
        else:
            n_step = max(len(syncs) - 1, 0)
            cut = int(syncs[-1]) if len(syncs) else 0
        # keep: the last SimSync with all after it, and the inputs before it
        # that belong to it (they arrived after the last stepped SimSync)
        carry = np.zeros(len(table), bool)
        carry[cut:] = True
        if not final:
            carry |= inp & (csync == n_step)
        self._carry = table.take(carry)
        self._carry_index = index[carry]
        now = ~carry
        if final:
            self.run.not_stepped += int(np.count_nonzero(inp & (csync == n_step)))
        self._chunk(table, index, now, sync, ecu, inp, csync, syncs[:n_step], final)

    def _chunk(self, table, index, now, sync, ecu, inp, csync, sync_rows, final) -> None:
        run = self.run
        core = self.core
        p0 = run.periods
        n = len(sync_rows)
        # --- recorded ECU frames, and the start-up EcuStatus
        rec_rows = np.flatnonzero(ecu & now)
        hello = hello_row = None
        if p0 == 0 and len(rec_rows) and not run.hello and not run.n_recorded:
            first = rec_rows[0]
            if csync[first] == 0 and table.arbitration_id[first] == self._status_id:
                t = round(float(table.timestamp[first]) - self.epoch, 6)
                frame = core.hello(t)
                run.hello = True
                run.n_replayed += 1
                hello = (frame.timestamp + self.epoch, frame)
                hello_row = int(first)
        rec_keys = p0 + csync[rec_rows] - 1
        run.n_recorded += len(rec_rows)
        # the recorded ECU closes each period with DriveFrame
        if len(sync_rows):
            after = rec_rows[rec_rows > sync_rows[-1]]
            self._answered = bool(np.any(table.arbitration_id[after] == self._closing_id))
        else:
            self._answered = self._answered or bool(
                np.any(table.arbitration_id[rec_rows] == self._closing_id))
        # --- inputs: counted all (as read), checked for the stepped periods
        seen = np.flatnonzero(inp & now)
        std = ~table.is_extended[seen]
        aid = table.arbitration_id[seen]
        run.unknown_ids += int(np.count_nonzero(~(std & np.isin(aid, self._known_ids))))
        run.inputs += int(np.count_nonzero(std & np.isin(aid, self._input_ids)))
        in_rows = seen[csync[seen] < n]
        in_step = csync[in_rows]
        sub = table.take(in_rows)
        encoders, currents, setpoints, rejects, n_operator = self._check(sub, in_step, n)
        core.operator_frames += n_operator
        # --- the control law, once per SimSync
        epoch = self.epoch
        ts = table.timestamp[sync_rows]
        t_list = [round(x - epoch, 6) for x in ts.tolist()]
        k0 = core.k
        step = core.step_checked
        no = ()
        sigs = []
        dues = []
        diag = []
        for p in range(n):
            sig, due = step(t_list[p], encoders[p], currents[p], setpoints.get(p, no),
                            rejects.get(p, no))
            sigs.append(sig)
            dues.append(due)
            if (k0 + p) % DIAGNOSTICS_EVERY == 0:
                r = core.rejects
                diag.append((r.wrong_crc, r.repeated, r.wrong_sequence, r.wrong_length,
                             r.unknown_id, r.out_of_range + r.decode_error))
        if n:
            if run.periods == 0:
                run.first_t = t_list[0]
            run.last_t = t_list[-1]
        run.periods += n
        # --- the ECU's frames, packed per message
        out = self._pack(sigs, np.array(dues, bool), diag, k0, n)
        frames = self._emit(out, np.asarray(t_list, dtype=np.float64) + epoch, p0, hello)
        self._compare(table, index, rec_rows, rec_keys, sync_rows, p0, frames, hello_row, final)

    # ------------------------------------------------------------------ checks

    def _check(self, sub: FrameTable, step: np.ndarray, n: int):
        """What the receiver makes of the frames of *n* periods (*step*: each frame's period).

        Returns the encoder speed and position and the currents of each
        period's last usable frame (None without one), the usable set-points per period (in
        order), the statuses of the dropped frames per period, and the number of
        operator frames (BenchControl, BenchFault: for the plant, not dropped as unknown).
        """
        fs = self._status
        remerr = sub.is_remote | sub.is_error
        std = ~sub.is_extended
        # the receiver's order: error/remote frame, identifier, length, CRC, counter
        drop_status = np.full(len(sub), fs.UNKNOWN_ID, object)
        drop_status[remerr] = fs.DECODE_ERROR
        dropped = np.ones(len(sub), bool)
        operator = std & ~remerr & np.isin(sub.arbitration_id, self._operator_ids)
        dropped[operator] = False
        encoders: list = [None] * n
        currents: list = [None] * n
        setpoints: dict[int, list] = {}
        for name, fid, cols in self._inputs:
            rows = np.flatnonzero(std & ~remerr & (sub.arbitration_id == fid))
            data = sub.data[rows]
            pre = np.full(len(rows), _PASS, np.int8)
            values, in_range = cols.unpack(data)
            if cols.protected:
                counter = (data[:, 1] & 0x0F).astype(np.int64)
                pre[counter > COUNTER_MAX] = _COUNTER_15
                pre[cols.crc(data) != data[:, 0]] = _WRONG_CRC
            pre[sub.dlc[rows] != cols.length] = _WRONG_LENGTH
            if cols.protected:
                usable, status = self._sequence(name, step[rows], pre, counter, in_range, n)
            else:  # no E2E state: length, then range (a message without protection)
                usable = (pre == _PASS) & in_range
                status = np.where(pre == _PASS, fs.OUT_OF_RANGE, fs.WRONG_LENGTH)
            dropped[rows] = ~usable
            drop_status[rows] = status
            pick = np.flatnonzero(usable)
            periods = step[rows[pick]]
            if name == "BenchSetpoint":
                fields = [values[s][pick].tolist() for s in _SETPOINT]
                for p, v in zip(periods.tolist(), zip(*fields)):
                    setpoints.setdefault(p, []).append(v)
                continue
            # the last usable frame of a period is the one the ECU holds
            last = np.ones(len(pick), bool)
            last[:-1] = periods[1:] != periods[:-1]
            pick, periods = pick[last], periods[last]
            # with the alive counter and the freshness: the core checks the
            # period index of this frame (EcuCore._fresh), as step() does
            age = (values["Counter"][pick].astype(np.int64).tolist(),
                   values["Freshness"][pick].astype(np.int64).tolist())
            if name == "EncoderFeedback":
                for p, v in zip(periods.tolist(), zip(values["Speed"][pick].tolist(),
                                                      values["Position"][pick].tolist(), *age)):
                    encoders[p] = v
            else:
                for p, v in zip(periods.tolist(), zip(values["Ia"][pick].tolist(),
                                                      values["Ib"][pick].tolist(),
                                                      values["Ic"][pick].tolist(), *age)):
                    currents[p] = v
        rejects: dict[int, list] = {}
        for i in np.flatnonzero(dropped).tolist():
            rejects.setdefault(int(step[i]), []).append(drop_status[i])
        return encoders, currents, setpoints, rejects, int(np.count_nonzero(operator))

    def _sequence(self, name: str, step: np.ndarray, pre: np.ndarray, counter: np.ndarray,
                  in_range: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
        """Alive-counter verdicts of one message's frames over *n* periods.

        The frames go through the message's :class:`P01CheckState` in order,
        and a feedback message's state hears of every period without a
        usable frame (``no_new_data``), as ``EcuCore._receive`` does. The
        common case is recognised first: every frame passes the checks
        before the counter, each period has exactly one, and each counter is
        the previous one plus one; then every verdict is OK and only the
        final state is set.

        Returns
        -------
        usable : ndarray of bool
        status : ndarray of FrameStatus (object)
        """
        fs = self._status
        state = self._p01[name]
        feedback = name in FEEDBACK
        m = len(step)
        if m and np.all(pre == _PASS) and np.all(in_range) and (
                not feedback or (m == n and np.array_equal(step, np.arange(n)))):
            first_ok = state.last_counter < 0 or (
                (int(counter[0]) - state.last_counter) % _MODULUS == 1)
            if first_ok and np.all(np.diff(counter) % _MODULUS == 1):
                state.last_counter = int(counter[-1])
                state.missed_periods = 0
                return np.ones(m, bool), np.full(m, fs.OK, object)
        usable = np.zeros(m, bool)
        status = np.empty(m, object)
        ok, ok_lost = fs.OK, fs.OK_SOME_LOST
        prechecked = {_WRONG_LENGTH: fs.WRONG_LENGTH, _WRONG_CRC: fs.WRONG_CRC,
                      _COUNTER_15: fs.OUT_OF_RANGE}
        to_status = FRAME_STATUS_OF_P01
        pre_l, cnt_l, rng_l, step_l = pre.tolist(), counter.tolist(), in_range.tolist(), \
            step.tolist()

        def one(j: int) -> bool:
            code = pre_l[j]
            if code != _PASS:
                status[j] = prechecked[code]
                return False
            st = to_status[state.update(cnt_l[j])[0]]
            if (st is ok or st is ok_lost) and not rng_l[j]:
                st = fs.OUT_OF_RANGE  # the counter is consumed, the values are not used
            status[j] = st
            good = st is ok or st is ok_lost
            usable[j] = good
            return good

        j = 0
        if feedback:
            for p in range(n):
                got = False
                while j < m and step_l[j] == p:
                    got = one(j) or got
                    j += 1
                if not got:
                    state.no_new_data()
        while j < m:
            one(j)
            j += 1
        return usable, status

    # ------------------------------------------------------------------ frames out

    def _pack(self, sigs: list, due: np.ndarray, diag: list, k0: int, n: int) -> dict:
        """The ECU's frames of *n* periods: per message, the periods and the payloads.

        The values and saturations are ``EcuCore._frames``'; the transmitters
        are the core's, so the alive counters continue across chunks and
        after the start-up EcuStatus.
        """
        out: dict[str, tuple[np.ndarray, np.ndarray]] = {}
        if not n:
            return out
        S = np.array(sigs, dtype=np.float64)
        col = {f: S[:, i] for i, f in enumerate(EcuSignals._fields)}
        k = k0 + np.arange(n)
        level = np.clip(col["residual_level"], 0.0, 65.535)
        everything = np.arange(n)
        rows = np.flatnonzero(due)
        out["EcuStatus"] = (rows, self._tx["EcuStatus"].pack_columns({
            "ActiveController": col["active_controller"][rows], "Alarm": col["alarm"][rows],
            "State": col["state"][rows], "SwitchReason": col["switch_reason"][rows],
            "FaultCode": col["fault_code"][rows], "ResidualLevel": level[rows],
            "E2EErrors": np.minimum(col["e2e_errors"][rows], 65535.0)}, len(rows)))
        rows = np.flatnonzero(k % STATUS_EVERY == 0)
        out["EcuFdi"] = (rows, self._tx["EcuFdi"].pack_columns({
            "Residual": np.clip(col["residual"][rows], -32.768, 32.767),
            "ResidualLevel": level[rows],
            "Threshold": np.clip(col["threshold"][rows], 0.0, 65.535)}, len(rows)))
        rows = np.flatnonzero(k % DIAGNOSTICS_EVERY == 0)
        d = np.minimum(np.array(diag, dtype=np.float64).reshape(-1, 6), 255.0)
        out["EcuDiagnostics"] = (rows, self._tx["EcuDiagnostics"].pack_columns(dict(zip(
            ("WrongCrc", "Repeated", "WrongSequence", "WrongLength", "UnknownId",
             "OutOfRange"), d.T)), len(rows)))
        out["DriveCommand"] = (everything, self._tx["DriveCommand"].pack_columns({
            "Enable": col["enable"], "IsdRef": col["isd_ref"], "IsqRef": col["isq_ref"],
            "Theta": col["theta"]}, n))
        out["DriveFrame"] = (everything, self._tx["DriveFrame"].pack_columns({
            "OmegaFrame": col["omega_frame"], "TorqueRef": col["torque_ref"],
            "FluxRef": col["flux_ref"]}, n))
        return out

    def _ordered(self, out: dict, ts: np.ndarray, p0: int, hello):
        """All replayed frames of the chunk in sending order (:class:`_Frames`)."""
        parts = []
        for name, (rows, data) in out.items():
            parts.append((rows, np.full(len(rows), _RANK[name]), name, data))
        stamps, ids, datas, keys, lengths = [], [], [], [], []
        if hello is not None:
            stamp, msg = hello
            stamps.append(np.array([stamp]))
            ids.append(np.array([msg.arbitration_id]))
            datas.append(_padded(np.frombuffer(bytes(msg.data), np.uint8).reshape(1, -1)))
            lengths.append(np.array([len(msg.data)]))
            keys.append(np.array([-1]))
        if parts:
            rows = np.concatenate([p[0] for p in parts])
            rank = np.concatenate([p[1] for p in parts])
            order = np.lexsort((rank, rows))
            fids = np.concatenate([np.full(len(p[0]), self._fid[p[2]]) for p in parts])
            data = np.concatenate([_padded(p[3]) for p in parts])
            width = np.concatenate([np.full(len(p[0]), p[3].shape[1]) for p in parts])
            stamps.append(ts[rows[order]])
            ids.append(fids[order])
            datas.append(data[order])
            keys.append(p0 + rows[order])
            lengths.append(width[order])
        if not stamps:
            return None
        return _Frames(np.concatenate(stamps), np.concatenate(ids), np.concatenate(datas),
                       np.concatenate(lengths), np.concatenate(keys))

    def _write(self, frames) -> None:
        """replay.log lines, as python-can's ``CanutilsLogWriter`` writes them."""
        if self._first_ts is None:
            self._first_ts = float(frames.stamps[0])
        first = self._first_ts
        ch = self.channel
        lines = []
        for ts, fid, data, n in zip(frames.stamps.tolist(), frames.ids.tolist(), frames.data,
                                    frames.lengths.tolist()):
            hexdata = data[:n].tobytes().hex().upper()
            lines.append(f"({ts if ts >= first else first:f}) {ch} {fid:03X}#{hexdata} T\n")
        self.out.write("".join(lines))

    def _emit(self, out: dict, ts: np.ndarray, p0: int, hello):
        frames = self._ordered(out, ts, p0, hello)
        if frames is None:
            return None
        self.run.n_replayed += len(frames.stamps) - (hello is not None)
        if self.out is not None:
            self._write(frames)
        return frames

    # ------------------------------------------------------------------ comparison

    def _compare(self, table: FrameTable, index: np.ndarray, rec_rows: np.ndarray,
                 rec_keys: np.ndarray, sync_rows: np.ndarray, p0: int, frames,
                 hello_row: int | None, final: bool) -> None:
        """Recorded against replayed frames of the chunk: as arrays, or one by one if any differ."""
        cmp_ = self.comparator
        run = self.run
        if final:
            run.tail_cut = bool(run.n_recorded) and not self._answered
            if run.tail_cut:
                run.tail_key = run.periods - 1
        if frames is None:
            frames = _Frames.empty()
        rec_ids = table.arbitration_id[rec_rows]
        same = cmp_.idle() and not run.tail_cut
        counts = {}
        for fid, name in self._ecu.items():
            if not same:
                break
            r = rec_rows[rec_ids == fid]
            p = frames.ids == fid
            width = self._length[name]
            counts[name] = len(r)
            same = (len(r) == int(np.count_nonzero(p))
                    and np.array_equal(rec_keys[rec_ids == fid], frames.keys[p])
                    and bool(np.all(table.dlc[r] == width))
                    and np.array_equal(table.data[r, :width], frames.data[p, :width]))
        if same:
            for name, n in counts.items():
                cmp_.matched(name, n)
            return
        self._compare_frame_by_frame(table, index, rec_rows, rec_keys, sync_rows, p0, frames,
                                     hello_row, final)

    def _compare_frame_by_frame(self, table, index, rec_rows, rec_keys, sync_rows, p0, frames,
                                hello_row, final) -> None:
        """The Comparator fed in the frame-by-frame engine's order (replay._step_on_sync).

        At each SimSync the periods before it are complete and the period's
        replayed frames follow; recorded frames come as they stand in the
        log; the start-up EcuStatus is answered just before its recorded
        frame. The same order of calls gives the same report, down to which
        of two equally early differences is the first divergence.
        """
        import can

        cmp_ = self.comparator
        replayed: dict[int, list] = {}
        for ts, fid, data, n, key in zip(frames.stamps.tolist(), frames.ids.tolist(),
                                         frames.data, frames.lengths.tolist(),
                                         frames.keys.tolist()):
            msg = can.Message(timestamp=ts, arbitration_id=fid, is_extended_id=False, dlc=n,
                              data=data[:n].tobytes())
            replayed.setdefault(key, []).append((ts, msg))
        keys = dict(zip(rec_rows.tolist(), rec_keys.tolist()))
        period = dict(zip(sync_rows.tolist(), range(p0, p0 + len(sync_rows))))
        for row in sorted(keys.keys() | period.keys()):
            k = period.get(row)
            if k is not None:
                if k:
                    cmp_.complete(k - 1)
                for ts, msg in replayed.get(k, ()):
                    cmp_.replayed(ts, msg, k)
                continue
            if row == hello_row:
                for ts, msg in replayed.get(-1, ()):
                    cmp_.replayed(ts, msg, -1)
            cmp_.recorded(int(index[row]), table.message(row), keys[row])
        run = self.run
        if run.tail_cut:
            cmp_.drop(run.tail_key)
        elif not final and len(sync_rows):
            cmp_.complete(p0 + len(sync_rows) - 1)


class _Frames(NamedTuple):
    """Replayed frames in sending order."""

    stamps: np.ndarray  # log time (s)
    ids: np.ndarray
    data: np.ndarray  # (n, 8), zero beyond the length
    lengths: np.ndarray
    keys: np.ndarray  # pairing key: the period, -1 for the start-up EcuStatus

    @classmethod
    def empty(cls) -> "_Frames":
        z = np.zeros(0, np.int64)
        return cls(np.zeros(0), z, np.zeros((0, DATA_WIDTH), np.uint8), z, z)


def _padded(data: np.ndarray) -> np.ndarray:
    if data.shape[1] == DATA_WIDTH:
        return data
    out = np.zeros((len(data), DATA_WIDTH), np.uint8)
    out[:, :data.shape[1]] = data
    return out
