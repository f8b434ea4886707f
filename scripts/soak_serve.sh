#!/usr/bin/env bash
# Soak test of `ctrail serve` with the reference controller (docs/soak.md):
# one planner process answers CYCLES observations (default 100 000) from
# controller episodes of STEPS lock-step steps each (default 100, run past
# the scenario's end), cycling over the four scenarios and their seeds, on
# a cheap planner setting (K = 8, depth 4, M = 2). Every SAMPLE cycles
# (default 10 000) it samples the planner's resident memory (VmRSS) and
# open files (/proc/PID/fd) into a CSV; at the end it prints the growth
# between the first sample and the last and fails when the goals are
# missed (RSS growth < 1 MB, open files growth 0).
#
#   bash scripts/soak_serve.sh [CYCLES] [STEPS] [SAMPLE]
#
# Writes out/soak/samples.csv, out/soak/summary.md and the two processes'
# logs. Nothing but the two local processes and their shared memory
# (a prefix of its own) is touched.
set -euo pipefail
cd "$(dirname "$0")/.."

cycles=${1:-100000}
steps=${2:-100}
every=${3:-10000}
out=out/soak
mkdir -p "$out"
prefix="soak$$_"

cargo build --release -q -p ctrail-host -p ctrail-controller
bin=target/release
cat >"$out/cheap.toml" <<'EOF'
samples = 2

[search]
simulations = 8
depth = 4
EOF

"$bin/ctrail" serve --config "$out/cheap.toml" --ipc-prefix "$prefix" >"$out/serve.log" 2>&1 &
serve=$!
stop() {
    kill -INT "$serve" 2>/dev/null || true
    wait "$serve" 2>/dev/null || true
}
trap stop EXIT

rss_kb() { awk '/^VmRSS:/ { print $2 }' "/proc/$serve/status"; }
open_files() { find "/proc/$serve/fd" -mindepth 1 -maxdepth 1 | wc -l; }

echo "cycles,rss_kb,open_files,elapsed_s,load_1min" >"$out/samples.csv"
scenarios=(highway merge roundabout intersection)
done=0
episode=0
next=$every
start=$(date +%s)
while [ "$done" -lt "$cycles" ]; do
    scenario=${scenarios[$((episode % 4))]}
    "$bin/ctrail-controller" --scenario "$scenario" --seed "$((episode / 4))" \
        --steps "$steps" --run-past-end --plan-timeout-ms 10000 \
        --ipc-prefix "$prefix" --out "$out/controller-last.json" >"$out/controller-last.log" 2>&1 ||
        { echo "controller episode $episode failed:" >&2; tail -5 "$out/controller-last.log" >&2; exit 1; }
    ran=$(sed -n 's/^done *\([0-9]*\) steps.*/\1/p' "$out/controller-last.log")
    applied=$(sed -n 's/^done .*(.*), \([0-9]*\) plans applied.*/\1/p' "$out/controller-last.log")
    if [ "${ran:-0}" -ne "$steps" ] || [ "${applied:-0}" -lt "$steps" ]; then
        echo "episode $episode ($scenario): $ran steps, $applied plans applied, wanted $steps" >&2
        tail -5 "$out/controller-last.log" >&2
        exit 1
    fi
    done=$((done + ran))
    episode=$((episode + 1))
    if [ "$done" -ge "$next" ]; then
        load=$(cut -d' ' -f1 /proc/loadavg)
        echo "$done,$(rss_kb),$(open_files),$(($(date +%s) - start)),$load" | tee -a "$out/samples.csv"
        next=$((next + every))
    fi
done

first=$(sed -n 2p "$out/samples.csv")
last=$(tail -n 1 "$out/samples.csv")
IFS=, read -r c0 rss0 fd0 _ _ <<<"$first"
IFS=, read -r c1 rss1 fd1 t1 _ <<<"$last"
growth=$((rss1 - rss0))
fds=$((fd1 - fd0))
planned=$(grep -c '^plan ' "$out/serve.log" || true)
{
    echo "# ctrail serve soak: $c1 cycles in $episode controller episodes of $steps steps"
    echo
    echo "Planner: K = 8, depth 4, M = 2, synthetic LLM; machine load (1 min) at each sample in the CSV."
    echo
    echo "| cycles | RSS (kB) | open files | elapsed (s) | load |"
    echo "|---|---|---|---|---|"
    tail -n +2 "$out/samples.csv" | awk -F, '{ printf "| %s | %s | %s | %s | %s |\n", $1, $2, $3, $4, $5 }'
    echo
    echo "Between cycle $c0 and cycle $c1: RSS grew by $growth kB, open files by $fds; serve planned $planned times, $t1 s in all."
} >"$out/summary.md"
cat "$out/summary.md"
if [ "$growth" -ge 1024 ] || [ "$fds" -ne 0 ]; then
    echo "soak FAILED: RSS +$growth kB (goal < 1024), open files +$fds (goal 0)" >&2
    exit 1
fi
