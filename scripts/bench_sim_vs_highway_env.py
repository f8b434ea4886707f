#!/usr/bin/env python3
"""Policy steps per second of highway-env's env.step and of ctrail's compact
simulator, side by side in one run, from the same initial states.

    pip install highway-env            # 1.12.2, headless
    python3 scripts/bench_sim_vs_highway_env.py [--out DIR]

For each episode, highway-v0 (highway-env's defaults: 4 lanes, density 1,
15 simulation frames per policy step, the default Kinematics observation)
is reset with its own seed, its state rounded to f32 (so that both sides
start from exactly the same numbers, as the sim_trace recorder does), and
exported in the highway shape of a sim_trace `input` (docs/sim_trace.md).
A seeded list of uniformly drawn meta-actions is played on it for
`--horizon` policy steps, whatever happens (crashes included), on both sides.

highway-env is timed on `env.step` alone (resetting and exporting are not);
the Rust side is `cargo bench -p ctrail-host --bench sim_vs_highway_env`,
which builds the worlds from the exported states, checks its final
vehicles against highway-env's, and times `World::step`. Each side runs
`--rounds` rounds over all episodes; the figure is the median of the
rounds' rates (steps over time), as the machine is small and noisy.

Prints a table and writes `sim_vs_highway_env.json` and `.md` to --out
(default: target/bench_sim_vs_highway_env).
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
import time
from pathlib import Path

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")

import warnings  # noqa: E402

warnings.filterwarnings("ignore")
import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402

import highway_env  # noqa: E402,F401  (registers the envs)
from highway_env.vehicle.behavior import IDMVehicle  # noqa: E402

warnings.filterwarnings("ignore")

ROOT = Path(__file__).resolve().parent.parent
# The recorder's f32 rounding, robust timers and IDM constant list, so the
# states this bench exports are made exactly as the sim_trace fixtures are.
sys.path.insert(0, str(ROOT / "fixtures"))
from record_sim_trace import ACTIONS_ALL, IDM_CONSTANTS, quantize_vehicle  # noqa: E402
ACTIONS = ACTIONS_ALL


def quantize(road) -> None:
    """Round every vehicle's continuous state to f32, in place, as the trace
    recorder does."""
    for v in road.vehicles:
        quantize_vehicle(v)


def export(env) -> dict:
    """The state after reset, as the highway `input` of a sim_trace fixture."""
    u = env.unwrapped
    road = u.road
    ids = {id(v): k for k, v in enumerate(road.vehicles)}

    def common(v) -> dict:
        return {
            "id": ids[id(v)],
            "kind": type(v).__name__,
            "x": float(v.position[0]),
            "y": float(v.position[1]),
            "heading": float(v.heading),
            "speed": float(v.speed),
            "lane": int(v.lane_index[2]),
            "target_lane": int(v.target_lane_index[2]),
            "target_speed": float(v.target_speed),
            "route": None,
            "crashed": bool(v.crashed),
        }

    ego = common(u.vehicle)
    ego["target_speeds"] = [float(s) for s in u.vehicle.target_speeds]
    ego["speed_index"] = int(u.vehicle.speed_index)
    others = []
    for v in road.vehicles:
        if v is u.vehicle:
            continue
        d = common(v)
        d["timer"] = float(v.timer)
        d["delta"] = float(v.DELTA)
        d["enable_lane_change"] = bool(v.enable_lane_change)
        others.append(d)
    cfg = u.config
    return {
        "scenario": "highway",
        "lanes": int(cfg["lanes_count"]),
        "speed_limit": 30.0,
        "road_length": 10000.0,
        "ego": ego,
        "others": others,
        "vehicle_order": [ids[id(v)] for v in road.vehicles],
        "idm_params": {k: float(getattr(IDMVehicle, k)) for k in IDM_CONSTANTS},
    }


def final_state(env) -> list:
    road = env.unwrapped.road
    return [
        {"id": k, "x": float(v.position[0]), "y": float(v.position[1]),
         "speed": float(v.speed), "crashed": bool(v.crashed)}
        for k, v in enumerate(road.vehicles)
    ]


def make_env(vehicles: int):
    return gym.make("highway-v0", config={
        "vehicles_count": vehicles - 1,
        "simulation_frequency": 15,
        "policy_frequency": 1,
    })


def python_side(args) -> tuple[list, dict]:
    """Episodes (state, actions, final vehicles) and highway-env's timings."""
    env = make_env(args.vehicles)
    amap = {n: i for i, n in env.unwrapped.action_type.actions.items()}
    rng = np.random.default_rng(args.seed)
    plans = [[ACTIONS[i] for i in rng.integers(0, len(ACTIONS), args.horizon)]
             for _ in range(args.episodes)]
    seeds = [args.seed * 1000 + e for e in range(args.episodes)]
    episodes = []
    rates = []
    for r in range(args.rounds):
        seconds = 0.0
        for e, (seed, plan) in enumerate(zip(seeds, plans)):
            env.reset(seed=seed)
            quantize(env.unwrapped.road)
            if r == 0:
                state = export(env)
            start = time.perf_counter()
            for name in plan:
                env.step(amap[name])
            seconds += time.perf_counter() - start
            if r == 0:
                episodes.append({"input": state, "actions": plan, "final": final_state(env)})
        rates.append(args.episodes * args.horizon / seconds)
        print(f"  highway-env round {r + 1}/{args.rounds}: {rates[-1]:.1f} steps/s",
              file=sys.stderr)
    env.close()
    vehicles = len(episodes[0]["input"]["others"]) + 1 if episodes else 0
    return episodes, {
        "side": "highway-env env.step (Python)",
        "episodes": args.episodes,
        "vehicles": vehicles,
        "steps_per_round": args.episodes * args.horizon,
        "rounds": len(rates),
        "steps_per_second": rates,
        "median_steps_per_second": statistics.median(rates),
    }


def rust_side(states: Path, rounds: int) -> dict:
    cmd = ["cargo", "bench", "-q", "-p", "ctrail-host", "--bench", "sim_vs_highway_env",
           "--", "--states", str(states), "--rounds", str(rounds)]
    out = subprocess.run(cmd, cwd=ROOT, check=True, capture_output=True, text=True)
    lines = [ln for ln in out.stdout.splitlines() if ln.startswith("{")]
    if not lines:
        raise RuntimeError(f"no report from {' '.join(cmd)}:\n{out.stdout}\n{out.stderr}")
    return json.loads(lines[-1])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--vehicles", type=int, default=16, help="vehicles, the ego included")
    ap.add_argument("--episodes", type=int, default=10, help="initial states")
    ap.add_argument("--horizon", type=int, default=20, help="policy steps per episode")
    ap.add_argument("--rounds", type=int, default=5, help="highway-env rounds (median)")
    ap.add_argument("--rust-rounds", type=int, default=51, help="Rust rounds (median)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=Path, default=ROOT / "target" / "bench_sim_vs_highway_env")
    args = ap.parse_args(argv)

    print("building the Rust bench ...", file=sys.stderr)
    subprocess.run(["cargo", "bench", "-q", "-p", "ctrail-host", "--bench",
                    "sim_vs_highway_env", "--no-run"], cwd=ROOT, check=True)
    print(f"highway-env {getattr(highway_env, '__version__', '?')}: {args.episodes} episodes x "
          f"{args.horizon} steps, {args.vehicles} vehicles", file=sys.stderr)
    episodes, py = python_side(args)
    args.out.mkdir(parents=True, exist_ok=True)
    states = args.out / "states.json"
    states.write_text(json.dumps({"episodes": episodes}))
    rs = rust_side(states, args.rust_rounds)

    ratio = rs["median_steps_per_second"] / py["median_steps_per_second"]
    result = {
        "what": "policy steps per second (1 policy step = 15 frames), highway-v0",
        "machine": f"{platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}",
        "highway_env_version": getattr(highway_env, "__version__", None),
        "vehicles": args.vehicles,
        "episodes": args.episodes,
        "horizon": args.horizon,
        "highway_env": py,
        "rust": rs,
        "ratio_rust_over_highway_env": ratio,
    }
    rows = [
        ("highway-env `env.step`", py),
        ("ctrail `World::step`", rs),
    ]
    table = [
        "| side | median policy steps/s | µs per step | rounds |",
        "|---|---:|---:|---:|",
    ]
    for name, side in rows:
        rate = side["median_steps_per_second"]
        table.append(f"| {name} | {rate:,.1f} | {1e6 / rate:,.1f} | {side['rounds']} |")
    table.append(f"| **ratio** (Rust / highway-env) | **{ratio:,.0f}x** | | |")
    notes = (
        f"{args.vehicles} vehicles (the ego included), {args.episodes} initial states from "
        f"highway-env's reset, {args.horizon} seeded random meta-actions each; "
        f"the Rust side ended within {rs['max_abs_deviation_x_y_speed']:.2e} m (m/s) of "
        f"highway-env's final states, {rs['vehicles_mismatched']} vehicles disagreeing on "
        f"`crashed`; `size_of::<World>()` = {rs['size_of_world_bytes']} bytes."
    )
    md = "\n".join(["# ctrail sim vs highway-env", "", *table, "", notes, ""])
    (args.out / "sim_vs_highway_env.json").write_text(json.dumps(result, indent=2) + "\n")
    (args.out / "sim_vs_highway_env.md").write_text(md)
    print("\n".join(table))
    print()
    print(notes)
    print(f"\nwritten: {args.out / 'sim_vs_highway_env.json'}, {args.out / 'sim_vs_highway_env.md'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
