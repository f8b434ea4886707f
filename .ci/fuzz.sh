#!/usr/bin/env bash
# Fuzz smoke runs (fuzz/README.md): every cargo-fuzz target of fuzz/ for a
# bounded time from its committed seeds. Fails on a crash (a panic, an
# assertion of the target, a sanitizer report) or on one input that runs
# longer than the time bound. New inputs go to a scratch corpus, never to
# the committed seeds.
#
#   bash .ci/fuzz.sh                 # every target, CTRAIL_FUZZ_SECONDS each
#   bash .ci/fuzz.sh parse_reply     # one target
#
# cargo-fuzz is installed once under ~/.cache/ctrail/cargo-fuzz, and the
# instrumented build kept in ~/.cache/ctrail/fuzz-target.
set -euo pipefail
cd "$(dirname "$0")/.."

seconds=${CTRAIL_FUZZ_SECONDS:-20}
# One input over this many seconds fails the run (a cycle of the cheap
# search the targets use takes milliseconds).
bound=${CTRAIL_FUZZ_TIMEOUT:-10}
version=0.13.2
root="$HOME/.cache/ctrail/cargo-fuzz"
if ! "$root/bin/cargo-fuzz" --version 2>/dev/null | grep -q "$version"; then
    cargo install cargo-fuzz --version "$version" --locked --root "$root"
fi
export PATH="$root/bin:$PATH"
# cargo-fuzz's sanitizer flags are nightly flags: stable takes them so.
export RUSTC_BOOTSTRAP=1
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$HOME/.cache/ctrail/fuzz-target}"

targets=("$@")
if [ ${#targets[@]} -eq 0 ]; then
    targets=(parse_reply observation_cycle bridge_line observation_msg highd_row)
fi

cd fuzz
scratch=$(mktemp -d)
trap 'rm -rf "$scratch"' EXIT
for t in "${targets[@]}"; do
    echo "--- fuzz $t: ${seconds} s, an input over ${bound} s fails"
    mkdir -p "$scratch/$t"
    # -O -a: optimised, with debug assertions (an overflow is a crash).
    status=0
    # regressions/<target>: inputs found by earlier runs and kept on purpose
    # (docs/hostile.md), read like the seeds.
    extra=()
    [ -d "regressions/$t" ] && extra=("regressions/$t")
    cargo fuzz run -O -a "$t" "$scratch/$t" "seeds/$t" "${extra[@]}" -- \
        -max_total_time="$seconds" -timeout="$bound" -rss_limit_mb=2048 \
        -print_final_stats=1 -artifact_prefix="$scratch/$t-" >"$scratch/$t.log" 2>&1 ||
        status=$?
    grep -E '^(#[0-9]+ +(INITED|DONE)|stat::(number_of_executed_units|average_exec_per_sec|peak_rss_mb|new_units_added)|==[0-9]+==|SUMMARY|ALARM|Test unit written|thread .* panicked)' \
        "$scratch/$t.log" || true
    if [ "$status" -ne 0 ]; then
        tail -n 40 "$scratch/$t.log" >&2
    fi
    if [ "$status" -ne 0 ]; then
        echo "fuzz $t FAILED (exit $status); the input:" >&2
        ls "$scratch/$t"-* >&2 2>/dev/null || true
        for f in "$scratch/$t"-*; do
            [ -f "$f" ] && mkdir -p artifacts/"$t" && cp "$f" artifacts/"$t"/
        done
        echo "copied to fuzz/artifacts/$t/; reproduce with: cargo fuzz run -O -a $t fuzz/artifacts/$t/<file>" >&2
        exit 1
    fi
done
echo "fuzz smoke: ${#targets[@]} target(s) passed"
