#!/usr/bin/env bash
# fuzz.sh SECONDS [FRAMES]: runs each atheris harness of fuzz/ for SECONDS on a
# scratch copy of its seed corpus and prints executions per second, coverage
# and the fuzzed frames pushed through the ECU core; then the ECU stream
# harness's volume pass (no coverage guidance, uninstrumented) until FRAMES
# frames (default 1000000) went through the core. Exit status: 0 when nothing
# failed, else 1 (the failing input is left as crash-* in fuzz-out/).
set -euo pipefail
cd "$(dirname "$0")/.."
SECONDS_EACH="${1:-120}"
VOLUME_FRAMES="${2:-1000000}"
PY=.venv/bin/python
OUT=fuzz-out
mkdir -p "$OUT"
status=0
for harness in candump ecu_stream; do
    work="$(mktemp -d)"
    cp -r "fuzz/corpus/$harness/." "$work/"
    log="$OUT/$harness.log"
    stats="$OUT/$harness.frames"
    rm -f "$stats"
    echo "fuzz: $harness for ${SECONDS_EACH} s"
    rc=0
    maxlen=4096; [ "$harness" = candump ] && maxlen=512  # the scanner's source runs byte by byte
    FUZZ_STATS_FILE="$stats" "$PY" "fuzz/fuzz_$harness.py" -max_total_time="$SECONDS_EACH" -max_len="$maxlen" \
        -print_final_stats=1 -artifact_prefix="$OUT/" "$work" >"$log" 2>&1 || rc=$?
    runs="$(sed -n 's/^stat::number_of_executed_units: *//p' "$log")"
    rate="$(sed -n 's/^stat::average_exec_per_sec: *//p' "$log")"
    cov="$(grep -o 'cov: [0-9]*' "$log" | tail -n1 | cut -d' ' -f2)"
    ft="$(grep -o 'ft: [0-9]*' "$log" | tail -n1 | cut -d' ' -f2)"
    echo "fuzz: $harness: ${runs:-?} inputs, ${rate:-?} exec/s, coverage ${cov:-?} edges, ${ft:-?} features, corpus $(ls "$work" | wc -l) inputs"
    if [ -f "$stats" ]; then
        read -r frames periods <"$stats"
        echo "fuzz: $harness: $frames fuzzed frames in $periods periods through EcuCore.step"
    fi
    if [ "$rc" != 0 ]; then
        echo "fuzz: $harness FAILED (exit $rc); log: $log"; tail -n 30 "$log"; status=1
    fi
    rm -rf "$work"
done
echo "fuzz: ecu_stream volume pass, $VOLUME_FRAMES frames"
FUZZ_OUT="$OUT" "$PY" fuzz/fuzz_ecu_stream.py --volume "$VOLUME_FRAMES" || status=1
exit "$status"
