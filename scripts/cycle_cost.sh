#!/usr/bin/env bash
# Instructions of one planning cycle per input, counted by callgrind, and
# compared per scenario and vehicle count (docs/hostile.md, "Bounded work").
#
#   bash scripts/cycle_cost.sh [--check RATIO] [--steps] FILE_OR_FOLDER...
#
# Each input is a `ctrail_host::cycle_input` file (the fuzz target
# observation_cycle's corpus, or its seeds). host/examples/cycle_cost.rs
# runs each valid one through recall, plan and update at the default
# configuration, one callgrind process per input, counting only inside
# that call (--toggle-collect), so every input gets its own count. Prints a Markdown table (one
# row per scenario and vehicle count: inputs, median, largest, their
# ratio, the costliest input) and writes out/cycle_cost/{costs.csv,table.md}.
# With --check RATIO it fails when, in any group of at least 3 inputs, the
# largest count exceeds RATIO times the group's median.
# CTRAIL_COST_OUT moves the output folder; CTRAIL_NO_BUILD=1 skips the build.
# With --steps it counts ten simulator steps of each input's world built
# without validation instead (how the simulator scales with the values).
set -euo pipefail
cd "$(dirname "$0")/.."

check=""
mode=()
while [ $# -gt 0 ]; do
    case "$1" in
        --check) check=$2; shift 2 ;;
        --steps) mode=(--steps); shift ;;
        *) break ;;
    esac
done
[ $# -gt 0 ] || { echo "usage: $0 [--check RATIO] [--steps] FILE_OR_FOLDER..." >&2; exit 2; }

[ -n "${CTRAIL_NO_BUILD:-}" ] || cargo build --release -q -p ctrail-host --example cycle_cost
out=${CTRAIL_COST_OUT:-out/cycle_cost}
mkdir -p "$out"
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
function=measured_cycle
[ ${#mode[@]} -eq 0 ] || function=measured_steps
# One input per process: its line on stdout, its count in cg.K.
k=0
for arg in "$@"; do
    if [ -d "$arg" ]; then find "$arg" -maxdepth 1 -type f | sort; else echo "$arg"; fi
done >"$work/files.txt"
: >"$work/inputs.txt"
while IFS= read -r file; do
    line=$(valgrind --tool=callgrind --callgrind-out-file="$work/cg.$k" \
        --toggle-collect="*$function*" \
        target/release/examples/cycle_cost "${mode[@]}" "$file" 2>>"$work/valgrind.log") ||
        { tail -20 "$work/valgrind.log" >&2; exit 1; }
    case "$line" in
        "") ;;
        -*) echo "$line" >>"$work/inputs.txt" ;;
        *) echo "$k ${line#* }" >>"$work/inputs.txt"; k=$((k + 1)) ;;
    esac
done <"$work/files.txt"

python3 - "$work" "$out" "$check" <<'EOF'
import glob, os, re, statistics, sys
work, out, check = sys.argv[1], sys.argv[2], sys.argv[3]
# cg.K holds the count of the K-th input (inside the measured call only).
counts = {}
for path in glob.glob(os.path.join(work, "cg.*")):
    m = re.search(r"\.(\d+)$", path)
    if not m:
        continue
    with open(path) as f:
        for line in f:
            if line.startswith("summary:") or line.startswith("totals:"):
                counts[int(m.group(1))] = int(line.split()[1])
                break
rows, refused = [], 0
with open(os.path.join(work, "inputs.txt")) as f:
    for line in f:
        index, path, scenario, vehicles, outcome = line.rstrip("\n").split(" ", 4)
        if index == "-":
            refused += 1
            continue
        rows.append((path, scenario, int(vehicles), counts.get(int(index)), outcome))
missing = [r for r in rows if r[3] is None]
if missing:
    sys.exit(f"no count for {len(missing)} inputs (callgrind dumps missing)")
with open(os.path.join(out, "costs.csv"), "w") as f:
    f.write("input,scenario,vehicles,instructions,outcome\n")
    for r in rows:
        f.write(f"{r[0]},{r[1]},{r[2]},{r[3]},{r[4]}\n")
groups = {}
for r in rows:
    groups.setdefault((r[1], r[2]), []).append(r)
table = ["| scenario | vehicles | inputs | median instructions | largest | largest / median | costliest input |",
         "|---|---|---|---|---|---|---|"]
worst = 0.0
for (scenario, vehicles), rs in sorted(groups.items()):
    values = [r[3] for r in rs]
    median = statistics.median(values)
    top = max(rs, key=lambda r: r[3])
    ratio = top[3] / median if median else float("inf")
    if len(rs) >= 3:
        worst = max(worst, ratio)
    table.append(f"| {scenario} | {vehicles} | {len(rs)} | {median:,.0f} | {top[3]:,} | {ratio:.2f} | {os.path.basename(top[0])} |")
text = "\n".join(table) + f"\n\n{len(rows)} inputs measured, {refused} refused by the validation (not measured); " \
       f"largest ratio in a group of 3 or more: {worst:.2f}\n"
with open(os.path.join(out, "table.md"), "w") as f:
    f.write(text)
print(text)
if check and worst > float(check):
    sys.exit(f"bounded work FAILED: a group's costliest input is {worst:.2f}x its median (bound {check}x)")
EOF
