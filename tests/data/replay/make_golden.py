"""Regenerate the golden replay log: ``python tests/data/replay/make_golden.py``.

Runs the bench on the ``short-noise`` scenario (the short paper-test2 variant:
rated load at 0.5 s, speed-sensor noise from 1.0 s, switch to K2 near 3.0 s)
with the ``default`` preset, in lockstep on the in-process virtual bus, and
stores its ``bus.log`` as ``golden-short-noise.log.gz`` next to this script.
tests/controller/test_replay.py replays it and expects the recorded
DriveCommand frames bit for bit, so run this again whenever the ECU core's
behaviour changes on purpose. The gzip header carries no time stamp, so the
same log gives the same file.
"""

from __future__ import annotations

import argparse
import gzip
import shutil
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
GOLDEN = HERE / "golden-short-noise.log.gz"
SCENARIO = "short-noise"
PRESET = "default"


def main() -> int:
    sys.path.insert(0, str(HERE.parents[2]))
    from emulator import bench

    with tempfile.TemporaryDirectory() as tmp:
        parser = argparse.ArgumentParser()
        bench.add_arguments(parser)
        args = parser.parse_args(["--scenario", SCENARIO, "--preset", PRESET, "--out", tmp,
                                  "--rerun", "off", "--quiet"])
        status = bench.main(args)
        if status != 0:
            print(f"make_golden: the bench run failed (exit {status})", file=sys.stderr)
            return status
        with open(Path(tmp) / "bus.log", "rb") as src, \
                gzip.GzipFile(GOLDEN, "wb", compresslevel=9, mtime=0) as dst:
            shutil.copyfileobj(src, dst)
    print(f"make_golden: wrote {GOLDEN.name} ({GOLDEN.stat().st_size / 1024:.0f} kB)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
