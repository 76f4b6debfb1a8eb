"""report.html: one self-contained page with the run's tables, plots and reproduce commands.

One cut-down short-noise run (1.2 s: the load step and the fault onset, no
switch, so some requirements pass and some fail) with an extra requirement
whose comment is HTML. The page is parsed with ``html.parser`` and checked
against the run's own files read back from disk (report.json, verdicts.json,
the PNGs), then loaded in a real headless Chromium, which must log no console
error. ``make test`` installs the browser where it can (tools/install-browser.sh).
"""

from __future__ import annotations

import argparse
import base64
import json
import re
import shlex
import shutil
import struct
import subprocess
from html.parser import HTMLParser
from pathlib import Path

import pytest

from emulator import bench

REPO = Path(__file__).resolve().parents[2]
HOSTILE = "<script>alert('x')</script> & \"quoted\" | pipe"
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


class Page(HTMLParser):
    """The tables (by class), images, <pre> texts and every tag of a page."""

    def __init__(self) -> None:
        super().__init__(convert_charrefs=True)
        self.tables: dict[str, list[dict]] = {}
        self.images: list[dict] = []
        self.pre: list[str] = []
        self.tags: list[tuple[str, dict]] = []
        self._table: str | None = None
        self._row: dict | None = None
        self._cell: list[str] | None = None
        self._in_pre = False
        self._header = {}

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        self.tags.append((tag, a))
        if tag == "table":
            self._table = a.get("class", "")
            self.tables.setdefault(self._table, [])
        elif tag == "tr" and self._table is not None:
            self._row = {"class": a.get("class"), "cells": [], "cell_classes": []}
        elif tag in ("td", "th") and self._row is not None:
            self._cell = []
            self._row["cell_classes"].append(a.get("class"))
        elif tag == "img":
            self.images.append(a)
        elif tag == "pre":
            self._in_pre = True
            self.pre.append("")

    def handle_endtag(self, tag):
        if tag in ("td", "th") and self._cell is not None:
            self._row["cells"].append("".join(self._cell))
            self._cell = None
        elif tag == "tr" and self._row is not None:
            self.tables[self._table].append(self._row)
            self._row = None
        elif tag == "table":
            self._table = None
        elif tag == "pre":
            self._in_pre = False

    def handle_data(self, data):
        if self._cell is not None:
            self._cell.append(data)
        if self._in_pre:
            self.pre[-1] += data


def parse(text: str) -> Page:
    p = Page()
    p.feed(text)
    p.close()
    return p


def body_rows(page: Page, cls: str) -> list[dict]:
    return page.tables[cls][1:]  # the first row is the header


def _scenario(folder: Path, duration: float) -> Path:
    text = (REPO / "emulator" / "scenarios" / "short-noise.toml").read_text()
    assert "duration = 3.5 " in text
    path = folder / "short-noise-cut.toml"
    path.write_text(text.replace("duration = 3.5 ", f"duration = {duration} ", 1)
                    + f'\n[[expect]]\ncheck = "detection_latency < 0"\ncomment = {json.dumps(HOSTILE)}\n')
    return path


def _run(argv: list[str]) -> int:
    parser = argparse.ArgumentParser()
    bench.add_arguments(parser)
    return bench.main(parser.parse_args(argv))


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    folder = tmp_path_factory.mktemp("html")
    scenario = _scenario(folder, 1.2)
    out = folder / "run"
    opened = []
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr("webbrowser.open", lambda url: opened.append(url) or True)
        code = _run(["--scenario", str(scenario), "--out", str(out), "--rerun", "off", "--quiet",
                     "--open"])
    text = (out / "report.html").read_text(encoding="utf-8")
    return code, out, parse(text), text, opened


def test_the_run_writes_report_html_and_opens_it(run):
    code, out, page, _, opened = run
    assert code == 1  # the impossible requirement fails; the run completed
    assert opened == [(out / "report.html").resolve().as_uri()]


def test_one_inline_image_per_png_with_the_files_bytes(run):
    _, out, page, _, _ = run
    pngs = sorted(out.glob("*.png"))
    assert len(pngs) >= 5
    assert sorted(img["alt"] for img in page.images) == sorted(p.stem for p in pngs)
    for img in page.images:
        prefix = "data:image/png;base64,"
        assert img["src"].startswith(prefix)
        data = base64.b64decode(img["src"][len(prefix):], validate=True)
        assert data == (out / f"{img['alt']}.png").read_bytes()
        # a real PNG: signature, then the IHDR chunk with a non-empty size
        assert data[:8] == PNG_SIGNATURE and data[12:16] == b"IHDR"
        width, height = struct.unpack(">II", data[16:24])
        assert width > 100 and height > 100


def test_a_png_an_earlier_run_left_in_the_folder_is_not_inlined(run, tmp_path):
    """--out may name a folder another run wrote into: only this run's plots go in."""
    import shutil

    from emulator.report_html import write_report_html

    _, out, page, _, _ = run
    copy = tmp_path / "reused"
    shutil.copytree(out, copy)
    shutil.copy(copy / "speed.png", copy / "timing.png")  # as a realtime run before would leave it
    write_report_html(copy, ["drive-emulator bench ..."], 0)
    again = parse((copy / "report.html").read_text(encoding="utf-8"))
    assert sorted(img["alt"] for img in again.images) == sorted(img["alt"] for img in page.images)
    assert "timing" not in [img["alt"] for img in again.images]


def _resolve(doc, key: str):
    """report.json's value at a dotted key with [i] indices ('phases[1].start_s')."""
    for part in re.findall(r"[^.\[\]]+|\[\d+\]", key):
        doc = doc[int(part[1:-1])] if part.startswith("[") else doc[part]
    return doc


def _leaves(doc) -> int:
    """Scalars of report.json, a list of scalars counted as one (as the page shows it)."""
    if isinstance(doc, dict):
        return sum(_leaves(v) for v in doc.values())
    if isinstance(doc, list) and any(isinstance(v, (dict, list)) for v in doc):
        return sum(_leaves(v) if isinstance(v, (dict, list)) else 1 for v in doc)
    return 1


def test_the_kpi_tables_hold_report_json_values(run):
    _, out, page, _, _ = run
    report = json.loads((out / "report.json").read_text())
    rows = body_rows(page, "kpi-all")
    assert len(rows) == _leaves({k: v for k, v in report.items() if k != "events"}) > 50
    for r in rows:
        key, text = r["cells"]
        assert json.loads(text) == _resolve(report, key), key
    summary = {r["cells"][0]: r["cells"][1] for r in body_rows(page, "kpi")}
    assert summary["detection delay"] == f"{report['detection']['detection_delay_s']:.3f} s"
    assert summary["load-step dip"] == f"{report['load_step']['dip_rpm']:.1f} rpm"
    assert summary["switch K1->K2"] == "-"  # cut before the switch
    events = [r["cells"] for r in body_rows(page, "events")]
    assert events == [[f"{e['t_s']:.3f}", e["kind"], e["text"]] for e in report["events"]]
    assert len(body_rows(page, "phases")) == len(report["phases"])


def test_the_verdict_table_is_verdicts_json_coloured(run):
    code, out, page, _, _ = run
    doc = json.loads((out / "verdicts.json").read_text())
    rows = body_rows(page, "verdicts")
    assert len(rows) == doc["total"] == 6 and doc["failed"] >= 2
    for r, v in zip(rows, doc["verdicts"], strict=True):
        _, verdict, check, measured, reason, comment = r["cells"]
        assert check == v["requirement"]["check"]
        assert verdict == ("PASS" if v["passed"] else "FAIL")
        assert r["class"] == ("pass" if v["passed"] else "fail")
        assert r["cell_classes"][1] == "verdict"
        assert reason == v["reason"]
        if v["measured"] is None:
            assert measured == "-"
        else:
            assert float(measured.split()[0]) == pytest.approx(v["measured"], rel=1e-5, abs=1e-12)
    # HTML in a comment is text, not markup
    assert rows[-1]["cells"][5] == HOSTILE
    assert not any(tag == "script" for tag, _ in page.tags)
    header = {r["cells"][0]: r["cells"][1] for r in page.tables["header"]}
    assert header["status"] == "completed"
    assert header["exit status"].startswith(f"{code}: ")


def test_nothing_is_fetched_from_outside(run):
    _, _, page, text, _ = run
    for tag, a in page.tags:
        assert tag not in ("link", "script", "iframe", "object"), tag
        for attr in ("src", "href"):
            assert attr not in a or a[attr].startswith("data:"), (tag, a.get(attr))
    assert "url(" not in text and "@import" not in text


def test_the_reproduce_command_reproduces_the_run(run, tmp_path):
    _, out, page, _, _ = run
    (cmds,) = [p for p in page.pre if "drive-emulator bench" in p]
    line = cmds.strip().splitlines()[-1]
    argv = shlex.split(line)
    assert argv[:2] == [".venv/bin/drive-emulator", "bench"]
    assert "--preset" in argv and "--scenario" in argv
    again = tmp_path / "again"
    assert _run(argv[2:] + ["--out", str(again), "--rerun", "off", "--quiet"]) == 1
    first = json.loads((out / "report.json").read_text())
    second = json.loads((again / "report.json").read_text())
    for doc in (first, second):  # the wall clock and the random bus channel differ
        doc.pop("timing")
        doc["run"] = {k: v for k, v in doc["run"].items()
                      if k not in ("wall_time", "real_time_factor", "bus")}
    assert second == first


def test_a_failing_html_writer_costs_only_report_html(tmp_path, capsys, monkeypatch):
    from emulator import report_html

    def broken(*args, **kwargs):
        raise RuntimeError("renderer bug")

    monkeypatch.setattr(report_html, "report_html", broken)
    scenario = _scenario(tmp_path, 1.05)
    text = scenario.read_text()
    # no requirements: the run would exit 0 but for the page
    scenario.write_text(text[:text.index("[[expect]]")])
    code = _run(["--scenario", str(scenario), "--out", str(tmp_path / "o"), "--rerun", "off",
                 "--quiet"])
    assert code == bench.EXIT_CODES["output_lost"]
    err = capsys.readouterr().err
    assert "report.html could not be written: RuntimeError: renderer bug" in err
    (wrote,) = [ln for ln in err.splitlines() if ln.startswith("bench: wrote ")]
    assert "report.html" not in wrote and "report.md" in wrote
    o = tmp_path / "o"
    assert not (o / "report.html").exists()
    for name in ("report.json", "report.md", "verdicts.json", "trace.parquet", "bus.log"):
        assert (o / name).is_file(), name
    assert list(o.glob("*.png"))


def test_open_without_a_browser_says_so_in_one_line(tmp_path, capsys, monkeypatch):
    page = tmp_path / "report.html"
    page.write_text("<!DOCTYPE html><title>x</title>")
    monkeypatch.setattr("webbrowser.open", lambda url: False)
    assert bench.open_report(page, __import__("sys").stderr) is False
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no browser found" in err[0]


# --------------------------------------------------------------------------- Chromium

def chromium() -> list[str] | None:
    """The headless Chromium command (Debian: chromium-headless-shell, or chromium --headless)."""
    for name in ("chromium-headless-shell", "/usr/lib/chromium/chromium-headless-shell"):
        path = shutil.which(name)
        if path:
            return [path]
    for name in ("chromium", "chromium-browser"):
        path = shutil.which(name)
        if path:
            return [path, "--headless"]
    return None


#: a console message or an uncaught exception, as Chromium logs them with --enable-logging
CONSOLE_ERROR = re.compile(r":CONSOLE[:(]|Uncaught")


def load_in_chromium(page: Path, profile: Path) -> tuple[str, list[str]]:
    """(the DOM after load, console lines) of *page* in headless Chromium."""
    cmd = chromium()
    # --no-sandbox: CI runs as root in a container, where the sandbox cannot start
    proc = subprocess.run([*cmd, "--no-sandbox", "--disable-gpu", "--no-first-run",
                           f"--user-data-dir={profile}", "--enable-logging=stderr", "--v=0",
                           "--dump-dom", page.resolve().as_uri()],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr[-2000:]
    return proc.stdout, [ln for ln in proc.stderr.splitlines() if CONSOLE_ERROR.search(ln)]


needs_chromium = pytest.mark.skipif(
    chromium() is None, reason="no headless Chromium (apt-get install chromium-headless-shell; "
                               "make test installs it as root: tools/install-browser.sh)")


@needs_chromium
def test_the_console_check_sees_errors(tmp_path):
    """The check can fail: a script error and a blocked outside image are both seen."""
    from emulator.report_html import CSP

    bad = tmp_path / "bad.html"
    bad.write_text(f'<!DOCTYPE html><html><head><meta http-equiv="Content-Security-Policy" '
                   f'content="{CSP}"><title>x</title></head><body>'
                   '<img src="https://example.invalid/a.png"><script>nope();</script></body></html>')
    _, errors = load_in_chromium(bad, tmp_path / "profile")
    assert any("example.invalid" in e for e in errors), errors


@needs_chromium
def test_report_html_loads_in_headless_chromium_without_console_errors(run, tmp_path):
    _, out, page, _, _ = run
    dom, errors = load_in_chromium(out / "report.html", tmp_path / "profile")
    assert errors == []
    loaded = parse(dom)
    for cls in ("header", "kpi", "verdicts", "events", "phases", "kpi-all"):
        assert len(loaded.tables[cls]) == len(page.tables[cls]) > 1, cls
    assert len(loaded.images) == len(list(out.glob("*.png")))
    assert all(img["src"].startswith("data:image/png;base64,") for img in loaded.images)
    assert [r["cells"] for r in loaded.tables["verdicts"]] == \
        [r["cells"] for r in page.tables["verdicts"]]


@needs_chromium
def test_chromium_decodes_every_image_at_its_png_size(run, tmp_path):
    """The page itself runs no script (its policy forbids any); a copy allowed one inline
    script records each image's decoded size, which must be the PNG's own (IHDR)."""
    from emulator.report_html import CSP

    _, out, _, text, _ = run
    assert text.count(CSP) == 1
    probe = tmp_path / "probe.html"
    probe.write_text(text.replace(CSP, CSP + "; script-src 'unsafe-inline'").replace(
        "</body>", "<script>window.addEventListener('load', () => { for (const i of "
        "document.images) i.setAttribute('data-decoded', i.naturalWidth + 'x' + "
        "i.naturalHeight); });</script></body>"), encoding="utf-8")
    dom, errors = load_in_chromium(probe, tmp_path / "profile")
    assert errors == []
    images = parse(dom).images
    assert len(images) == len(list(out.glob("*.png")))
    for img in images:
        data = (out / f"{img['alt']}.png").read_bytes()
        width, height = struct.unpack(">II", data[16:24])
        assert img.get("data-decoded") == f"{width}x{height}", img["alt"]
