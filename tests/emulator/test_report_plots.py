"""The report's plots read at a glance: event labels measured with matplotlib's
text extents on a real bench trace with many close events, the label layout
against a brute-force check, and the spectrum's Welch PSD against scipy."""

from __future__ import annotations

import argparse
import itertools
import json

import numpy as np
import pytest
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from emulator import bench
from emulator.plots import LABEL_PAD_PX, stack_labels
from emulator.scenario import SCENARIO_DIR

#: events of the close-events run, s: five labelled times within 35 ms
CLOSE_EVENTS = """
[[load]]
kind = "step"
t = 0.05
torque = 32.93

[[parameter_changes]]
t = 0.055
j_factor = 1.2
f_v_factor = 1.3

[[faults]]
name = "speed-noise"
kind = "noise"
message = "EncoderFeedback"
signal = "Speed"
start = 0.06
stop = 0.085
sigma = 10.0
"""


@pytest.fixture(scope="module")
def close_events_run(tmp_path_factory):
    """Figures saved by a 0.3 s bench run whose events lie within a few ms of each other."""
    out = tmp_path_factory.mktemp("close")
    text = (SCENARIO_DIR / "short-noise.toml").read_text(encoding="utf-8")
    head = text[: text.index("[[load]]")].replace("duration = 3.5", "duration = 0.3")
    scenario = out / "close.toml"
    scenario.write_text(head + CLOSE_EVENTS, encoding="utf-8")
    saved: list[Figure] = []
    original = Figure.savefig

    def recording_savefig(self, *args, **kwargs):
        saved.append(self)
        return original(self, *args, **kwargs)

    parser = argparse.ArgumentParser()
    bench.add_arguments(parser)
    mp = pytest.MonkeyPatch()
    mp.setattr(Figure, "savefig", recording_savefig)
    try:
        code = bench.main(parser.parse_args(["--scenario", str(scenario), "--out", str(out / "run"),
                                             "--rerun", "off", "--quiet"]))
    finally:
        mp.undo()
    assert code in (0, 1)  # short-noise's requirements are cut off: none to fail
    report = json.loads((out / "run" / "report.json").read_text(encoding="utf-8"))
    return saved, report


def _label_boxes(fig: Figure):
    """Window extents (px) of the free texts of *fig* (event labels, titles
    placed as figure texts, annotations), and of its axes' plotting areas."""
    canvas = FigureCanvasAgg(fig)
    canvas.draw()
    renderer = canvas.get_renderer()
    texts = list(fig.texts) + [t for ax in fig.axes for t in ax.texts]
    texts = [t for t in texts if t.get_visible() and t.get_text().strip()]
    boxes = [(t.get_text(), t.get_window_extent(renderer)) for t in texts]
    areas = [ax.get_window_extent(renderer) for ax in fig.axes]
    return boxes, areas, fig.bbox


def test_the_run_has_close_events(close_events_run):
    _, report = close_events_run
    times = sorted(e["t_s"] for e in report["events"] if e["kind"] not in ("end", "speed_ref"))
    # four or more within 40 ms of a 0.6 s trace: a few px apart on the time axis
    assert sum(1 for t in times if t - times[0] <= 0.04) >= 4, times


def test_labels_do_not_overlap_and_stay_inside_the_figure(close_events_run):
    figures, report = close_events_run
    checked = 0
    for fig in figures:
        boxes, areas, fbox = _label_boxes(fig)
        if not boxes:
            continue  # no time axis (the spectrum)
        checked += 1
        # the load step, the J/fv change, the fault onset, its end: at least
        # three labels even where close ones share one
        assert len(boxes) >= 3, [b[0] for b in boxes]
        for text, b in boxes:
            assert fbox.x0 <= b.x0 and b.x1 <= fbox.x1 and fbox.y0 <= b.y0 and b.y1 <= fbox.y1, text
            for area in areas:
                # a label over the plotting area hides data (and is clipped by nothing)
                assert not _overlap(b, area), (text, b, area)
        for (ta, a), (tb, b) in itertools.combinations(boxes, 2):
            assert not _overlap(a, b), (ta, tb)
    assert checked >= 6  # speed, torque, currents, flux, residual, controller, phase currents


def _overlap(a, b, tol: float = 0.5) -> bool:
    """Whether two boxes share more than a *tol* px seam."""
    return (min(a.x1, b.x1) - max(a.x0, b.x0) > tol) and (min(a.y1, b.y1) - max(a.y0, b.y0) > tol)


def test_stack_labels_against_brute_force():
    rng = np.random.default_rng(7)
    pad, hi = LABEL_PAD_PX, 800.0
    for _ in range(200):
        n = int(rng.integers(1, 12))
        # anchors at least pad apart (closer ones are merged before the layout)
        anchors = np.sort(rng.choice(np.arange(85.0, 760.0, pad + 1.0), size=n, replace=False))
        widths = rng.uniform(20.0, 140.0, size=n)
        placed = stack_labels(list(anchors), list(widths), hi=hi, pad=pad)
        spans = [(p.left, p.left + w, p.row, x) for p, w, x in zip(placed, widths, anchors)]
        for left, right, row, x in spans:
            assert 0.0 <= left and right <= hi
            assert left == pytest.approx(x) or right == pytest.approx(x)  # hangs on its leader
        flipped = any(right == pytest.approx(x) and left < x for left, right, _, x in spans)
        for (la, ra, rowa, xa), (lb, rb, rowb, xb) in itertools.permutations(spans, 2):
            if rowa == rowb:
                assert ra + pad <= lb or rb + pad <= la
            if rowb > rowa:  # b's leader passes a's row at xb, a's label may not be there
                # unless a is flipped to end at hi: then it may cover b's
                # leader in every row (stack_labels' one exception)
                if not (flipped and ra == pytest.approx(xa)):
                    assert not (la - pad < xb < ra + pad)
        if not flipped:
            assert max(p.row for p in placed) < n  # never the fallback row


@pytest.mark.parametrize("n, nperseg", [(5000, 1024), (3001, 1024), (700, 700), (701, 701)])
def test_welch_psd_is_scipys(n, nperseg):
    from scipy.signal import welch

    from emulator.report import welch_psd

    rng = np.random.default_rng(n)
    fs = 1000.0
    t = np.arange(n) / fs
    x = rng.standard_normal(n) + 3.0 * t + np.sin(2 * np.pi * 50.0 * t)
    f_ref, p_ref = welch(x, fs=fs, nperseg=nperseg, detrend="linear")
    f, p = welch_psd(x, fs, nperseg)
    np.testing.assert_array_equal(f, f_ref)
    # sums of ~1000 products of O(1) terms: a few ulp of the largest bin
    np.testing.assert_allclose(p, p_ref, rtol=0, atol=1e-12 * p_ref.max())


def test_welch_psd_integrates_to_the_variance():
    from emulator.report import welch_psd

    # Parseval: unit white noise plus a unit sine have variance 1 + 1/2; over
    # 97 segments of 1024 the estimate's relative spread is about 1 %
    rng = np.random.default_rng(3)
    fs, n = 1000.0, 50_000
    t = np.arange(n) / fs
    x = rng.standard_normal(n) + np.sin(2 * np.pi * 50.0 * t)
    f, p = welch_psd(x, fs, 1024)
    assert np.sum(p) * (f[1] - f[0]) == pytest.approx(1.5, rel=0.05)
    # the sine's power sits at 50 Hz
    assert abs(f[np.argmax(p)] - 50.0) <= f[1] - f[0]


def test_envelope_is_the_min_and_max_of_each_bin():
    from emulator.plots import envelope

    rng = np.random.default_rng(5)
    n, bins = 10_007, 300
    t = np.arange(n) * 1e-3
    y = rng.standard_normal(n)
    y[100:160] = np.nan  # unfilled rows: skipped, not propagated
    te, ye = envelope(t, y, bins)
    size = -(-n // bins)
    for k in range(0, len(ye) // 2):
        chunk = y[k * size:(k + 1) * size]
        if np.isnan(chunk).all():
            assert np.isnan(ye[2 * k]) and np.isnan(ye[2 * k + 1])
        else:
            assert ye[2 * k] == np.nanmin(chunk) and ye[2 * k + 1] == np.nanmax(chunk)
        assert te[2 * k] == t[k * size] and te[2 * k + 1] == t[min((k + 1) * size, n) - 1]
    assert np.nanmin(ye) == np.nanmin(y) and np.nanmax(ye) == np.nanmax(y)
    short = np.arange(50.0)
    assert envelope(short, short, bins)[1] is short  # short traces drawn as they are


def test_speed_figure_zooms_on_load_fault_and_switch():
    from emulator.report import speed_figure

    t = np.arange(-300, 3000) * 1e-3
    ref = np.where(t >= 0.0, 150.0, 0.0)
    cols = {"t": t, "speed_ref": ref, "speed_true": ref - np.where(t >= 1.0, 2.0, 0.0),
            "speed_meas": ref}
    evs = [(0.0, "speed_ref", "speed reference 1432 rpm"), (1.0, "load", "load step +10 N·m"),
           (1.5, "fault_start", "speed-noise: noise"), (1.503, "alarm", "FDI alarm raised"),
           (2.0, "switch", "switch K1 -> K2"), (3.0, "end", "end of run")]
    ef = speed_figure(cols, evs)
    titles = [ax.get_title() for ax in ef.zooms]
    assert titles == ["load step at 1.000 s", "fault onset at 1.500 s", "switch K1->K2 at 2.000 s"]
    for ax, t_ev in zip(ef.zooms, (1.0, 1.5, 2.0)):
        lo, hi = ax.get_xlim()
        assert lo == pytest.approx(t_ev - 0.1) and hi == pytest.approx(t_ev + 0.6)
    # the speed error panel: ref - true, in rpm (2 rad/s = 19.1 rpm after the load)
    err = next(ln for ln in ef.panels[1].lines if ln.get_label() == "ref - true").get_ydata()
    assert np.nanmax(err) == pytest.approx(2.0 * 60.0 / (2.0 * np.pi))
    # labels for every event but the end, the fault onset and the alarm 3 ms apart in one
    texts = sorted(t.get_text() for t in ef.labels)
    assert texts == ["fault onset / alarm", "load step", "speed ref", "switch K1->K2"]


def test_a_flickering_alarm_gets_three_labels_and_a_count():
    from emulator.report import MAX_ALARM_LABELS, event_marks

    evs = [(0.1 * k, "alarm", "FDI alarm raised") for k in range(1, 8)]
    evs += [(0.05, "alarm_clear", "FDI alarm cleared"), (1.0, "end", "end of run")]
    labels = [m.label for m in event_marks(sorted(evs))]
    assert MAX_ALARM_LABELS == 3
    assert labels == ["alarm", "alarm", "alarm (+4 more)"]
