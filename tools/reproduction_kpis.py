"""Fill the bench KPI block of docs/reproduction.md: paper-test2 with each preset.

Runs the bench (lockstep, embedded virtual bus, Rerun off) on paper-test2 with
the `paper`, `paper-swapped` and `designed` presets, and once more per preset
with the switching law off (K1 throughout), then writes the KPIs between the
BENCH-KPI markers of docs/reproduction.md with
controller.design.reproduction.kpi_table. The rest of the page comes from
``python -m controller.design.reproduction`` and is left as it is.

Usage: .venv/bin/python tools/reproduction_kpis.py [--page docs/reproduction.md]
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import re
import sys
import tempfile
from pathlib import Path

import numpy as np

from controller.design.reproduction import KPI_MARK_BEGIN, KPI_MARK_END, kpi_table
from emulator import bench
from emulator.trace import read_trace

RPM = 60.0 / (2.0 * np.pi)
REPO = Path(__file__).resolve().parents[1]
PRESETS = {
    "paper (K1 = eq. 23, K2 = eq. 22, paper residual)": "paper",
    "paper-swapped (K1 = eq. 23, K2 = eq. 22)": "paper-swapped",
    "designed (D-K; frame angle from the integrated speed)": "designed",
    "default (designed; frame angle from the encoder position)": "default",
}


def run(scenario: str, preset: str, out: Path) -> tuple[dict, dict]:
    parser = argparse.ArgumentParser()
    bench.add_arguments(parser)
    args = parser.parse_args(["--scenario", scenario, "--preset", preset, "--out", str(out),
                              "--rerun", "off", "--quiet"])
    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
        status = bench.main(args)
    report_path = out / "report.json"
    report = json.loads(report_path.read_text()) if report_path.exists() else None
    # exit 1 from a completed run is a failed [[expect]] requirement: the paper's
    # claims do not all hold on every preset (docs/findings.md), and the KPIs
    # are what this table is for
    completed = report is not None and report["run"]["status"] == "completed"
    if status != 0 and not (status == 1 and completed):
        raise SystemExit(f"bench {scenario} / {preset} failed with status {status}")
    return report, read_trace(out / "trace.parquet")


def window_std(trace: dict, column: str, a: float, b: float) -> float:
    w = (trace["t"] >= a) & (trace["t"] < b)
    return float(np.std(trace[column][w]))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--page", default=str(REPO / "docs" / "reproduction.md"))
    opts = ap.parse_args()
    text = (REPO / "emulator" / "scenarios" / "paper-test2.toml").read_text()
    rows = {}
    with tempfile.TemporaryDirectory() as tmp:
        k1_only = Path(tmp) / "paper-test2-k1-only.toml"
        k1_only.write_text(re.sub(r'controller_mode\s*=\s*"FTC"',
                                  'controller_mode = "FORCE_K1"', text))
        for label, preset in PRESETS.items():
            print(f"paper-test2 with {preset} ...", file=sys.stderr, flush=True)
            report, tr = run("paper-test2", preset, Path(tmp) / preset)
            _, tr1 = run(str(k1_only), preset, Path(tmp) / f"{preset}-k1")
            det, sw, load = report["detection"], report["switch"], report["load_step"] or {}
            err = (tr["speed_ref"] - tr["speed_true"]) * RPM
            before6 = (tr["t"] >= 5.0) & (tr["t"] < 6.0)
            rows[label] = {
                "load dip (rpm)": load.get("dip_rpm"),
                "mean error 5-6 s (rpm)": float(np.mean(err[before6])),
                "false alarms": det.get("false_alarms"),
                "first alarm (s)": (det.get("alarm_times_s") or [None])[0],
                "switch (s)": sw.get("switch_time_s"),
                "speed std 10-12 s (rpm)": window_std(tr, "speed_true", 10, 12) * RPM,
                "speed std 12-18 s (rpm)": window_std(tr, "speed_true", 12, 18) * RPM,
                "speed std 12-18 s, K1 only (rpm)": window_std(tr1, "speed_true", 12, 18) * RPM,
                "torque std 10-12 s (N·m)": window_std(tr, "torque_true", 10, 12),
                "torque std 12-18 s (N·m)": window_std(tr, "torque_true", 12, 18),
            }
    page = Path(opts.page)
    old = page.read_text()
    block = (KPI_MARK_BEGIN + "\n"
             "paper-test2 in the bench (lockstep, virtual bus, `tools/reproduction_kpis.py`): "
             "1450 rpm, 1 Wb, rated load 32.9 N·m at 1 s, J +20 % and fv +30 % at 6 s, "
             "speed-sensor noise σ = 10 rad/s from 10 s, switch held 2 s. Speeds are the "
             "plant's true speed; \"K1 only\" is the same run with the switching law off.\n\n"
             + kpi_table(rows) + "\n")
    new = old[:old.index(KPI_MARK_BEGIN)] + block + old[old.index(KPI_MARK_END):]
    page.write_text(new)
    print(f"wrote the bench KPIs into {page}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
