"""When a node fails, the bench stops, keeps everything it has and says what happened."""

from __future__ import annotations

import argparse
import json

import can

from emulator import bench
from emulator.trace import read_trace


def run(tmp_path, *extra: str) -> int:
    parser = argparse.ArgumentParser()
    bench.add_arguments(parser)
    return bench.main(parser.parse_args(["--scenario", "short-noise", "--out", str(tmp_path),
                                         "--rerun", "off", "--quiet", *extra]))


def test_ecu_that_stops_answering_fails_the_run_and_keeps_the_outputs(tmp_path, monkeypatch,
                                                                       capsys):
    original = bench.InProcessEcu.service

    def service(self):
        if len(self.signals) < 500:
            original(self)
        else:
            self.bus.drain()  # the ECU has hung: it takes its frames and never answers

    monkeypatch.setattr(bench.InProcessEcu, "service", service)
    assert run(tmp_path, "--timeout", "0.05") == 1
    err = capsys.readouterr().err
    assert "stopped early: the ECU did not answer period 500" in err
    # the 500 periods before the hang are all there
    trace = read_trace(tmp_path / "trace.parquet")
    assert len(trace["t"]) == 500
    report = json.loads((tmp_path / "report.json").read_text())
    assert report["run"]["status"] == "incomplete"
    assert "did not answer period 500" in report["run"]["error"]
    with can.LogReader(str(tmp_path / "bus.log")) as reader:
        frames = list(reader)
    assert frames, "the bus log must keep the frames of the run so far"


def test_bad_inputs_are_refused_before_anything_runs(tmp_path, capsys):
    assert run(tmp_path / "a", "--preset", "no-such-preset") == 2
    assert "no-such-preset" in capsys.readouterr().err
    assert run(tmp_path / "b", "--bus", "nosuchinterface:x") == 2
    assert "nosuchinterface" in capsys.readouterr().err
    assert not (tmp_path / "a").exists() and not (tmp_path / "b").exists()


def test_ecu_that_dies_mid_run_keeps_an_incomplete_report_with_exit_4(tmp_path, monkeypatch,
                                                                      capsys):
    """The in-process counterpart of the ECU process being killed: the core raises at period 300."""
    from controller.core import EcuCore

    step = EcuCore.step

    def dying_step(self, t, frames):
        if self.k == 300:
            raise MemoryError("simulated crash")
        return step(self, t, frames)

    monkeypatch.setattr(EcuCore, "step", dying_step)
    assert run(tmp_path) == bench.EXIT_CODES["ecu_exited"] == 4
    err = capsys.readouterr().err
    assert "Traceback" not in err and "simulated crash" in err
    report = json.loads((tmp_path / "report.json").read_text())
    assert report["run"]["status"] == "incomplete"
    assert "the ECU core raised MemoryError: simulated crash in period 300" in report["run"]["error"]
    assert report["run"]["periods"] == 300
    assert len(read_trace(tmp_path / "trace.parquet")["t"]) == 300


def test_run_that_ends_before_period_0_keeps_a_report_with_exit_5(tmp_path, monkeypatch, capsys):
    from controller.core import EcuCore

    def dead_on_arrival(self, t, frames):
        raise RuntimeError("no flux model")

    monkeypatch.setattr(EcuCore, "step", dead_on_arrival)
    assert run(tmp_path) == bench.EXIT_CODES["no_period"] == 5
    assert "Traceback" not in capsys.readouterr().err
    report = json.loads((tmp_path / "report.json").read_text())
    assert report["run"]["status"] == "incomplete" and report["run"]["periods"] == 0
    assert "no flux model" in report["run"]["error"]
    assert "incomplete" in (tmp_path / "report.md").read_text()


def test_a_full_disk_for_the_trace_keeps_the_report_with_exit_6(tmp_path, monkeypatch, capsys):
    """The trace writer fails (ENOSPC): the report, KPIs and bus.log are still written, the run
    is incomplete and says which file was lost. It used to end in a traceback with no report."""
    import errno

    def full(cols, path):
        raise OSError(errno.ENOSPC, "No space left on device", str(path))

    monkeypatch.setattr(bench, "write_parquet", full)
    assert run(tmp_path) == bench.EXIT_CODES["output_lost"]
    captured = capsys.readouterr()
    assert "Traceback" not in captured.err
    assert "trace.parquet could not be written" in captured.err
    report = json.loads((tmp_path / "report.json").read_text())
    assert report["run"]["status"] == "incomplete"
    assert "No space left on device" in report["run"]["error"]
    assert (tmp_path / "bus.log").stat().st_size > 0
    assert "detection" in captured.out  # the KPI table still printed


def test_a_report_that_cannot_be_written_is_one_line_and_exit_6(tmp_path, monkeypatch, capsys):
    import errno

    from emulator import report as report_module

    def full(*args, **kwargs):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(report_module, "write_report", full)
    assert run(tmp_path) == bench.EXIT_CODES["output_lost"]
    err = capsys.readouterr().err
    assert "Traceback" not in err
    assert "the report could not be written: [Errno 28] No space left on device" in err
    assert (tmp_path / "trace.parquet").exists() and (tmp_path / "bus.log").stat().st_size > 0


def test_ctrl_c_while_the_report_is_written_finishes_it_and_exits_130(tmp_path, monkeypatch):
    """Ctrl-C during the output stage is held until the report is written, then exit 130."""
    import os
    import signal

    from emulator import report as report_module

    original = report_module.write_report

    def interrupted(*args, **kwargs):
        os.kill(os.getpid(), signal.SIGINT)  # delivered before the next bytecode runs
        return original(*args, **kwargs)

    monkeypatch.setattr(report_module, "write_report", interrupted)
    # what the process had: Python's default_int_handler, or SIG_IGN when it was
    # started in the background by a non-interactive shell (as a CI job may be)
    before = signal.getsignal(signal.SIGINT)
    assert run(tmp_path) == 130
    report = json.loads((tmp_path / "report.json").read_text())
    assert report["run"]["periods"] > 0 and (tmp_path / "report.md").exists()
    assert (tmp_path / "verdicts.json").exists()
    assert signal.getsignal(signal.SIGINT) is before  # the held handler is put back
