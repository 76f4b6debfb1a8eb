"""No output is lost: a missing viewer is refused before the run, a sink that fails
after the run still leaves the report, and Ctrl-C or a diverging plant stop the run
with the report of what is there."""

from __future__ import annotations

import argparse
import json
import socket
import sys

import pytest

from emulator import bench, rerun_log


def run(tmp_path, *extra: str, rerun: str = "off") -> int:
    parser = argparse.ArgumentParser()
    bench.add_arguments(parser)
    return bench.main(parser.parse_args(["--scenario", "short-noise", "--out", str(tmp_path),
                                         "--rerun", rerun, "--quiet", *extra]))


def _closed_loopback_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_connect_without_a_viewer_is_refused_before_the_run(tmp_path, capsys):
    url = f"rerun+http://127.0.0.1:{_closed_loopback_port()}/proxy"
    assert run(tmp_path / "out", rerun=f"connect={url}") == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and url in err[0] and "no Rerun viewer" in err[0]
    assert not (tmp_path / "out").exists()


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="the display check is Linux's")
def test_spawn_without_display_or_viewer_is_refused_before_the_run(tmp_path, capsys,
                                                                  monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    monkeypatch.setattr(rerun_log, "viewer_listening", lambda url: False)
    assert run(tmp_path / "out", rerun="spawn") == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "spawn" in err[0], err
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("sink", ["bogus", "save:", "connect="])
def test_bad_rerun_sink_is_one_line(tmp_path, capsys, sink):
    assert run(tmp_path / "out", rerun=sink) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--rerun" in err[0]


def test_save_under_a_file_is_refused(tmp_path, capsys):
    (tmp_path / "f").write_text("x")
    assert run(tmp_path / "out", rerun=f"save:{tmp_path / 'f' / 'x.rrd'}") == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "is a file" in err[0]


def test_a_sink_failing_at_close_still_leaves_the_report(tmp_path, capsys, monkeypatch):
    def close(self):
        raise RuntimeError("gRPC has been unable to connect for 9s")

    monkeypatch.setattr(rerun_log.TraceLogger, "close", close)
    monkeypatch.setattr(bench, "_check_rerun_sink", lambda sink, out: None)
    code = run(tmp_path, rerun="save")
    assert code == bench.EXIT_CODES["output_lost"]
    out = capsys.readouterr()
    assert "gRPC has been unable to connect" in out.err
    assert "speed" in out.out.lower()  # the KPI table is printed
    report = json.loads((tmp_path / "report.json").read_text())
    assert report["run"]["status"] == "incomplete"
    assert "gRPC has been unable to connect" in report["run"]["error"]
    assert (tmp_path / "report.md").is_file()
    assert list(tmp_path.glob("*.png"))


@pytest.mark.parametrize("edit", [("j = 0.01 ", "j = 1e-300 #"),
                                  ("torque = 32.93 ", "torque = 32.93e6 #")])
def test_scenarios_that_drove_the_plant_to_nan_are_refused_at_load(tmp_path, capsys, edit):
    """These two once ran and died mid-run in the encoder; the range check now refuses them."""
    from emulator.scenario import SCENARIO_DIR

    text = (SCENARIO_DIR / "short-noise.toml").read_text()
    assert edit[0] in text
    scenario = tmp_path / "diverging.toml"
    scenario.write_text(text.replace(edit[0], edit[1], 1))
    parser = argparse.ArgumentParser()
    bench.add_arguments(parser)
    code = bench.main(parser.parse_args(["--scenario", str(scenario), "--out", str(tmp_path / "o"),
                                         "--rerun", "off", "--quiet"]))
    assert code == 2
    err = capsys.readouterr().err
    assert "diverging.toml" in err and "is outside" in err, err


def test_a_plant_state_going_non_finite_stops_the_run_with_a_report(tmp_path, capsys,
                                                                    monkeypatch):
    """Whatever drives the model out of its range (a combination the per-key ranges let
    through): the run ends at that period with a report, not with a traceback."""
    from emulator.plant import DrivePlant

    original = DrivePlant.advance
    calls = {"n": 0}

    def advance(self, command):
        truth = original(self, command)
        calls["n"] += 1
        return truth._replace(speed=float("nan")) if calls["n"] >= 700 else truth

    monkeypatch.setattr(DrivePlant, "advance", advance)
    parser = argparse.ArgumentParser()
    bench.add_arguments(parser)
    code = bench.main(parser.parse_args(["--scenario", "short-noise", "--out", str(tmp_path / "o"),
                                         "--rerun", "off", "--quiet"]))
    assert code == bench.EXIT_CODES["incomplete"]
    err = capsys.readouterr().err
    assert "plant state not finite at t = " in err
    report = json.loads((tmp_path / "o" / "report.json").read_text())
    assert report["run"]["status"] == "incomplete"
    assert "plant state not finite" in report["run"]["error"]
    assert report["run"]["periods"] == 699


def test_ctrl_c_mid_run_exits_130_with_the_report(tmp_path, capsys, monkeypatch):
    original = bench.InProcessEcu.service

    def service(self):
        if len(self.signals) == 500:
            raise KeyboardInterrupt
        original(self)

    monkeypatch.setattr(bench.InProcessEcu, "service", service)
    assert run(tmp_path) == bench.EXIT_CODES["interrupted"]
    report = json.loads((tmp_path / "report.json").read_text())
    assert report["run"]["status"] == "incomplete"
    assert "Ctrl-C" in report["run"]["error"]
    assert (tmp_path / "report.md").is_file()


def test_ctrl_c_at_start_up_exits_130(monkeypatch, capsys):
    from emulator import cli, scenario

    def interrupted(*a, **k):
        raise KeyboardInterrupt

    monkeypatch.setattr(scenario, "load_scenario", interrupted)
    assert cli.main(["bench", "--scenario", "short-noise", "--rerun", "off"]) == 130


def test_a_bus_that_cannot_be_opened_is_refused_before_any_output(tmp_path, capsys,
                                                                 monkeypatch):
    from dbc import busspec
    from dbc.errors import BusSpecError

    def no_driver(spec):
        raise BusSpecError(f"{spec}: cannot open: pcanbasic library not found.")

    monkeypatch.setattr(busspec, "open_bus", no_driver)
    assert run(tmp_path / "out", "--bus", "pcan:PCAN_USBBUS1,bitrate=1000000") == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "pcanbasic library not found" in err[0]
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("where", ["file", "file/sub"])
def test_out_that_cannot_be_a_folder_is_refused(tmp_path, capsys, where):
    (tmp_path / "file").write_text("x")
    assert run(tmp_path / where) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "is a file" in err[0]


def test_record_to_mf4_without_asammdf_says_how_to_get_it(tmp_path, capsys, monkeypatch):
    import sys

    monkeypatch.setitem(sys.modules, "asammdf", None)  # an import of it now fails
    assert run(tmp_path / "out", "--record", str(tmp_path / "x.mf4")) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "asammdf" in err[0] and "pip install 'drive-hil-bench[mf4]'" in err[0]
    assert not (tmp_path / "out").exists()


def test_ecu_trace_under_a_file_is_refused_at_start(tmp_path, capsys):
    from controller import cli

    (tmp_path / "file").write_text("x")
    code = cli.main(["run", "--bus", "virtual:trace-check", "--trace",
                     str(tmp_path / "file" / "t.parquet"), "--max-periods", "1"])
    assert code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--trace" in err[0]


def test_limit_counters_reach_the_report_and_agree_with_the_trace(tmp_path):
    import numpy as np

    from emulator.trace import read_trace

    assert run(tmp_path) == 0
    report = json.loads((tmp_path / "report.json").read_text())
    counters = report["limits"]["counters"]
    v = np.asarray(read_trace(tmp_path / "trace.parquet")["v_limit_active"])
    n_inner = 10  # short-noise: 10 kHz inner loop, 1 ms periods
    assert counters["voltage_limit_periods"] == np.count_nonzero(v > 0) > 0
    assert counters["voltage_limit_inner_steps"] == int(round(v.sum() * n_inner))
    assert report["limits"]["voltage"]["periods"] == counters["voltage_limit_periods"]
    # a lockstep run has no wall-clock schedule: no realtime timing, and the report says why
    assert report["timing"]["realtime"] is None
    assert "lockstep" in report["timing"]["realtime_reason"]
    md = (tmp_path / "report.md").read_text()
    assert "## Realtime timing" in md and not (tmp_path / "timing.png").exists()
