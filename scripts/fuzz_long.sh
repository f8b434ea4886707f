#!/usr/bin/env bash
# The documented long fuzz run (docs/hostile.md, "Fuzzing"): each target in
# turn, one process at a time, niced, from its committed seeds into a
# corpus of its own (fuzz/corpus/<target>, ignored by git), until it has
# run its executions or its time, whichever comes first. Each line of the
# plan is TARGET RUNS SECONDS.
#
#   bash scripts/fuzz_long.sh [TARGET:RUNS:SECONDS ...]
#
# Writes out/fuzz-long/<target>.log and out/fuzz-long/summary.md (one row
# per target: executions, rate, corpus size before and after, crashes,
# inputs over the time bound, the 1-minute load at start and end). Fails
# when any target crashed or timed out; the input is kept in
# fuzz/artifacts/<target>/.
set -uo pipefail
cd "$(dirname "$0")/.."

plan=("$@")
if [ ${#plan[@]} -eq 0 ]; then
    plan=(observation_cycle:1000000:1200 parse_reply:10000000:2400
          observation_msg:1000000:900 bridge_line:1000000:900 highd_row:1000000:900)
fi
bound=${CTRAIL_FUZZ_TIMEOUT:-10}
root="$HOME/.cache/ctrail/cargo-fuzz"
export PATH="$root/bin:$PATH" RUSTC_BOOTSTRAP=1
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$HOME/.cache/ctrail/fuzz-target}"
out=out/fuzz-long
mkdir -p "$out"
summary="$out/summary.md"
{
    echo "| target | executions | exec/s | seconds | corpus before → after | crashes | over ${bound} s | load start → end |"
    echo "|---|---|---|---|---|---|---|---|"
} >"$summary"
failed=0
cd fuzz
for item in "${plan[@]}"; do
    IFS=: read -r t runs seconds <<<"$item"
    corpus=corpus/$t
    mkdir -p "$corpus" "artifacts/$t"
    before=$(find "$corpus" -type f | wc -l)
    load0=$(cut -d' ' -f1 /proc/loadavg)
    start=$(date +%s)
    echo "$(date -u +%H:%M:%S) $t: up to $runs executions or $seconds s" >&2
    nice -n 10 cargo fuzz run -O -a "$t" "$corpus" "seeds/$t" -- \
        -runs="$runs" -max_total_time="$seconds" -timeout="$bound" -rss_limit_mb=2048 \
        -print_final_stats=1 -artifact_prefix="artifacts/$t/" >"../$out/$t.log" 2>&1
    status=$?
    elapsed=$(($(date +%s) - start))
    load1=$(cut -d' ' -f1 /proc/loadavg)
    after=$(find "$corpus" -type f | wc -l)
    execs=$(sed -n 's/^stat::number_of_executed_units: *//p' "../$out/$t.log" | tail -1)
    rate=$(sed -n 's/^stat::average_exec_per_sec: *//p' "../$out/$t.log" | tail -1)
    crashes=$(grep -c -E 'deadly signal|panicked|ERROR: AddressSanitizer|ERROR: libFuzzer: (fuzz target exited|out-of-memory)' "../$out/$t.log")
    timeouts=$(grep -c 'ERROR: libFuzzer: timeout' "../$out/$t.log")
    echo "| $t | ${execs:-?} | ${rate:-?} | $elapsed | $before → $after | $crashes | $timeouts | $load0 → $load1 |" >>"../$summary"
    if [ "$status" -ne 0 ]; then
        echo "$t FAILED (exit $status): see $out/$t.log and fuzz/artifacts/$t/" >&2
        failed=1
    fi
done
cat "../$summary"
exit "$failed"
