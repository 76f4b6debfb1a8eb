"""``drive-emulator compare`` on two short in-process bench runs (paper Test 1's
K1 and K2 scenarios, cut to 0.6 s): the KPI table holds the reports' values,
the PNG is a PNG, bad folders exit 2 with one line."""

from __future__ import annotations

import argparse
import io
import json
import re

import pytest

from emulator import bench, compare
from emulator.scenario import SCENARIO_DIR

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def _short(name: str, folder) -> str:
    """*name*'s scenario at 0.6 s: load at 0.1 s, J/fv at 0.2 s, noise from 0.3 s."""
    text = (SCENARIO_DIR / f"{name}.toml").read_text(encoding="utf-8")
    text = text[: text.index("[[expect]]")]  # its requirements look at 4-15 s
    for pattern, new in ((r"^duration = 15\.0", "duration = 0.6"), (r"^t = 1\.0", "t = 0.1"),
                         (r"^t = 5\.0", "t = 0.2"), (r"^start = 10\.0", "start = 0.3")):
        text, n = re.subn(pattern, new, text, flags=re.M)
        assert n == 1, pattern
    path = folder / f"{name}-short.toml"
    path.write_text(text, encoding="utf-8")
    return str(path)


@pytest.fixture(scope="module")
def two_runs(tmp_path_factory):
    base = tmp_path_factory.mktemp("compare")
    dirs = []
    for name in ("paper-test1-k1", "paper-test1-k2"):
        parser = argparse.ArgumentParser()
        bench.add_arguments(parser)
        out = base / name
        code = bench.main(parser.parse_args(["--scenario", _short(name, base), "--out", str(out),
                                             "--rerun", "off", "--quiet"]))
        assert code == 0
        dirs.append(out)
    return dirs


def _run(argv):
    parser = argparse.ArgumentParser()
    compare.add_arguments(parser)
    out, err = io.StringIO(), io.StringIO()
    code = compare.main(parser.parse_args([str(a) for a in argv]), stdout=out, stderr=err)
    return code, out.getvalue(), err.getvalue()


def _json_value(report, path):
    for k in path:
        report = report[k]
    return report


def test_table_holds_each_reports_values(two_runs, tmp_path):
    code, out, err = _run([*two_runs, "--out", tmp_path])
    assert code == 0, err
    reports = [json.loads((d / "report.json").read_text(encoding="utf-8")) for d in two_runs]
    rows = {r.name: r for r in compare.kpi_rows(reports)}
    # the KPIs straight from report.json, by their own keys
    expected = {
        "load-step dip": ("load_step", "dip_rpm"),
        "load-step recovery": ("load_step", "recovery_time_s"),
        "scenario": ("run", "scenario"),
        "preset": ("run", "preset"),
        "E2E errors": ("e2e_errors", "total"),
    }
    for name, path in expected.items():
        values = tuple(_json_value(r, path) for r in reports)
        if all(v is None for v in values):
            assert name not in rows  # in no report: no row
        else:
            assert rows[name].values == values, name
    assert rows["load-step dip"].values[0] > 10.0  # a real dip, not a default
    # per phase: each report's phases, matched by span and start event
    for j, r in enumerate(reports):
        for p in r["phases"]:
            key = f"speed std {p['start_s']:.2f}-{p['end_s']:.2f} s {p['starts_with']}"
            if p["speed_std_rpm"] is not None:
                assert rows[key].values[j] == p["speed_std_rpm"]
    # the printed table: one line per row, each run's cell the value rounded to the row's digits
    lines = {ln.split("  ")[0].strip(): ln for ln in out.splitlines()[1:]}
    header = out.splitlines()[0].split()
    assert header[1:] == [d.name for d in two_runs]
    for row in compare.kpi_rows(reports):
        label = f"{row.name} ({row.unit})" if row.unit else row.name
        cells = lines[label][len(label):].split()
        assert len(cells) == 2, lines[label]
        for cell, v in zip(cells, row.values):
            if v is None:
                assert cell == "-"
            elif row.digits is None:
                assert cell == str(v)
            else:
                assert float(cell) == pytest.approx(v, abs=0.51 * 10.0 ** -row.digits)
    png = tmp_path / "compare.png"
    assert png.read_bytes()[:8] == PNG_MAGIC
    md = (tmp_path / "compare.md").read_text(encoding="utf-8")
    assert "](compare.png)" in md and "load-step dip (rpm)" in md
    # the K1 and K2 scenarios differ, and the table says which column is which
    assert rows["scenario"].values[0] != rows["scenario"].values[1]


def test_existing_output_needs_force(two_runs, tmp_path):
    (tmp_path / "compare.png").write_bytes(b"old")
    code, out, err = _run([*two_runs, "--out", tmp_path])
    assert code == 2 and out == "" and len(err.strip().splitlines()) == 1 and "--force" in err
    assert (tmp_path / "compare.png").read_bytes() == b"old"
    code, _, err = _run([*two_runs, "--out", tmp_path, "--force"])
    assert code == 0, err
    assert (tmp_path / "compare.png").read_bytes()[:8] == PNG_MAGIC


def test_bad_folders_exit_2_with_one_line(two_runs, tmp_path):
    empty = tmp_path / "empty"
    empty.mkdir()
    broken = tmp_path / "broken"
    broken.mkdir()
    (broken / "report.json").write_text("{not json", encoding="utf-8")
    (broken / "trace.parquet").write_bytes((two_runs[0] / "trace.parquet").read_bytes())
    bad_trace = tmp_path / "bad_trace"
    bad_trace.mkdir()
    (bad_trace / "report.json").write_bytes((two_runs[0] / "report.json").read_bytes())
    (bad_trace / "trace.parquet").write_bytes(b"PAR1 not parquet")
    for folder, words in ((empty, "not a run folder"), (tmp_path / "missing", "no such folder"),
                          (broken, "unreadable"), (bad_trace, "unreadable")):
        code, out, err = _run([two_runs[0], folder, "--out", tmp_path / "o"])
        assert code == 2, (folder, err)
        assert out == "" and len(err.strip().splitlines()) == 1 and words in err, err
        assert not (tmp_path / "o").exists()  # nothing written
    code, _, err = _run([two_runs[0], "--out", tmp_path / "o"])
    assert code == 2 and "two or more" in err
