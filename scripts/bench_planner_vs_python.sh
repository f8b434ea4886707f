#!/usr/bin/env bash
# ctrail's plan() against an MCTS over the Python highway-env, side by side
# in one run (issue 4, item 6).
#
#   scripts/bench_planner_vs_python.sh            # 8, 16, 32 vehicles
#   PY_RUNS=5 scripts/bench_planner_vs_python.sh  # more Python runs
#
# 1. `cargo bench -p ctrail-host --bench planner` (criterion): plan() with
#    K = 50, depth 10 at 8/16/32 vehicles, recall() + update() at 16; its
#    medians land in <target>/bench/planner.json.
# 2. scripts/mcts_highway_env.py: the same K, depth and gamma over the real
#    highway-v0 (deep copy of the env per simulation, as rl-agents), the
#    median of PY_RUNS (default 3) seeded scenes per vehicle count.
# 3. A Markdown table (vehicles, Rust median µs per plan, Python median s
#    per plan, ratio) on stdout and in <target>/bench/planner_vs_python.md,
#    the same as JSON in <target>/bench/planner_vs_python.json.
#
# The two run one after the other (never concurrently: the machine has 2
# cores); both report medians. Needs `pip install highway-env`
# (1.12.x). Environment: PYTHON (default python3), PY_RUNS, VEHICLES
# (default "8 16 32"), CARGO_TARGET_DIR (default <repo>/target).
set -euo pipefail

root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
target="${CARGO_TARGET_DIR:-$root/target}"
out="$target/bench"
python="${PYTHON:-python3}"
runs="${PY_RUNS:-3}"
vehicles="${VEHICLES:-8 16 32}"
export SDL_VIDEODRIVER=dummy SDL_AUDIODRIVER=dummy

if ! "$python" -c 'import highway_env, gymnasium' 2>/dev/null; then
    echo "error: $python cannot import highway_env: pip install highway-env" >&2
    exit 1
fi
mkdir -p "$out"
rm -f "$out/planner.json" "$out/mcts_highway_env.json"

echo "== 1/2: Rust plan() (criterion, cargo bench -p ctrail-host --bench planner)" >&2
(cd "$root" && cargo bench -p ctrail-host --bench planner) >&2

echo "== 2/2: Python MCTS over highway-env ($runs runs per count)" >&2
# shellcheck disable=SC2086  # $vehicles is a list of numbers
"$python" "$root/scripts/mcts_highway_env.py" --vehicles $vehicles --runs "$runs" \
    --json "$out/mcts_highway_env.json" >/dev/null

"$python" - "$out" <<'EOF'
import json, os, platform, statistics, sys, time

out = sys.argv[1]
rust = json.load(open(os.path.join(out, "planner.json")))
py = json.load(open(os.path.join(out, "mcts_highway_env.json")))
plans = {r["vehicles"]: r for r in rust["results"] if r["benchmark"] == "plan()"}
others = [r for r in rust["results"] if r["benchmark"] != "plan()"]
median = lambda xs: statistics.median(xs) if xs else None
rust_steps = {s["vehicles"]: median(s["per_scene"]) for s in rust.get("plan_model_steps", [])}
rows = []
for p in py["results"]:
    n = p["vehicles"]
    r = plans.get(n)
    rust_us = r["median_us"] if r else None
    ratio = p["median_s"] * 1e6 / rust_us if rust_us else None
    rows.append({
        "vehicles": n,
        "rust_median_us": rust_us,
        "rust_plans_per_s": 1e6 / rust_us if rust_us else None,
        "python_median_s": p["median_s"],
        "python_runs": p["runs"],
        "rust_model_steps": rust_steps.get(n),
        "python_env_steps": p["env_steps_median"],
        "ratio": ratio,
        "at_least_1000x": ratio is not None and ratio >= 1000,
    })

cfg = rust["config"]
lines = [
    "# ctrail plan() vs an MCTS over the Python highway-env",
    "",
    f"K = {cfg['simulations']}, depth {cfg['depth']}, gamma {cfg['gamma']:.4g}; highway-v0, "
    f"{cfg['lanes']} lanes, density {cfg['density']}; one planning step. "
    f"Rust: criterion median over {cfg['scenes_per_count']} seeded scenes (trust-aware PUCT, "
    f"{cfg['samples']} synthetic replies recalled per cycle, outside the timing). "
    f"Python: highway-env {py['highway_env']} (Python {py['python']}), UCB1, deep copy of "
    f"the env per simulation, median of {py['results'][0]['runs'] if py['results'] else 0} "
    f"seeded scenes. Same invocation, one after the other, on {os.cpu_count()} cores "
    f"({platform.machine()}), {time.strftime('%Y-%m-%d %H:%M:%S')}.",
    "",
    "| vehicles | Rust median µs per plan | Rust plans/s | Python median s per plan | ratio (Python / Rust) | model steps per plan (Rust / Python) |",
    "|---:|---:|---:|---:|---:|---:|",
]
fmt = lambda v, f: "n/a" if v is None else format(v, f)
for r in rows:
    lines.append(
        f"| {r['vehicles']} | {fmt(r['rust_median_us'], '.1f')} | {fmt(r['rust_plans_per_s'], '.0f')} "
        f"| {r['python_median_s']:.3f} | {fmt(r['ratio'], ',.0f')}× "
        f"| {fmt(r['rust_model_steps'], 'g')} / {r['python_env_steps']:g} |"
    )
lines += ["", "| other Rust benchmark | vehicles | median µs | per second | target |", "|---|---:|---:|---:|---|"]
for r in others:
    t = r.get("target_us")
    verdict = "" if t is None else f"≤ {t:g} µs: {'met' if r['median_us'] <= t else 'missed'}"
    lines.append(f"| {r['benchmark']} | {r['vehicles']} | {r['median_us']:.1f} | {r['per_second']:.0f} | {verdict} |")
lines += ["", "Model steps: policy steps (15 frames each) one search took, median over the scenes (Rust: the first cycle of a fresh planner on each); "
          "a simulation stops early at a crash, so both fall short of K x depth = "
          f"{cfg['simulations'] * cfg['depth']}."]
lines += ["", f"size_of::<Planner<World>>() at the defaults: {rust['size_of_planner_bytes']} bytes "
          f"(World alone {rust['size_of_world_bytes']} bytes)."]
md = "\n".join(lines) + "\n"
open(os.path.join(out, "planner_vs_python.md"), "w").write(md)
json.dump({"rows": rows, "rust": rust, "python": py}, open(os.path.join(out, "planner_vs_python.json"), "w"), indent=2)
print(md)
print(f"written: {os.path.join(out, 'planner_vs_python.md')} and .json", file=sys.stderr)
EOF
