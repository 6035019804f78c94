#!/usr/bin/env bash
# Runs fuzz targets one at a time (2 shared cores: never two fuzzers at once), each for
# FUZZ_SECONDS (default 600), logging to target/fuzz-logs/<target>.log. Targets come from the
# arguments, or one per line from $FUZZ_QUEUE (default target/fuzz-logs/queue; read afresh before each target, so
# targets can be appended while it runs). Run from the repository root.
set -u
cd "$(dirname "$0")/.."
logs=target/fuzz-logs
mkdir -p "$logs"
seconds=${FUZZ_SECONDS:-600}
queue=${FUZZ_QUEUE:-$logs/queue}
next() {
    if [ $# -gt 0 ]; then echo "$1"; return; fi
    [ -s "$queue" ] || return 1
    head -n1 "$queue"
    sed -i 1d "$queue"
}
run() {
    local t=$1 features=""
    # The station targets build with the root package, in their own target dir so that
    # building them never holds the lock a driver target waits for.
    case "$t" in station_toml|sensor_csv|allan_csv|http_extract) features="--features station --target-dir target-station" ;; esac
    echo "$(date -u +%FT%TZ) start $t" >> "$logs/runs.txt"
    (cd fuzz && cargo +nightly fuzz run $features "$t" -- -max_total_time="$seconds" -rss_limit_mb=2048 \
        -timeout=20 -print_final_stats=1) > "$logs/$t.log" 2>&1
    echo "$(date -u +%FT%TZ) end $t rc=$?" >> "$logs/runs.txt"
}
if [ $# -gt 0 ]; then
    for t in "$@"; do run "$t"; done
else
    while t=$(next); do run "$t"; done
fi
