#!/usr/bin/env python3
"""Lets ctrail drive the real Python highway-env.

    pip install highway-env==1.12.2
    cargo build --release -p ctrail-host
    python3 adapters/highway_env/drive.py [--scenario highway] [--seed 0] [--steps 10] \
        [--setting seen|unseen] [--ctrail target/release/ctrail] [--out out/highway-env] \
        [-- <ctrail bridge flags, e.g. --llm http://127.0.0.1:8765/v1 --samples 5>]

Each policy step, the ego and every other vehicle of highway-env's road
become ctrail's `Observation` (the core's serde form: m, m/s, rad, lane 0
the leftmost, as highway-env numbers lanes), which goes to `ctrail bridge`
as one JSON line with the reward of the step before; the plan's action is
executed with `env.step`. Beside it, a second copy of the environment from
the same seed hands its ego to highway-env's own human-like driver
(`IDMVehicle.create_from(ego)`, SPEC section 9's reference), so ADE, FDE
and success are computed against the trajectory that driver takes.

Prints a row per step and the metrics, and writes `drive.json` (every
step: the observation sent, ctrail's answer, the action executed, reward,
crash, both ego positions) to --out. Exits non-zero when ctrail cannot be
started or stops answering; a request ctrail refuses is recorded and the
step runs IDLE.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
from pathlib import Path

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")

import warnings  # noqa: E402

warnings.filterwarnings("ignore")
import gymnasium as gym  # noqa: E402

import highway_env  # noqa: E402,F401  (registers the envs)
from highway_env.vehicle.behavior import IDMVehicle  # noqa: E402

warnings.filterwarnings("ignore")

ROOT = Path(__file__).resolve().parents[2]
ENV_IDS = {
    "highway": "highway-v0",
    "merge": "merge-v0",
    "roundabout": "roundabout-v0",
    "intersection": "intersection-v0",
}
SCENARIO_NAMES = {
    "highway": "Highway",
    "merge": "Merge",
    "roundabout": "Roundabout",
    "intersection": "Intersection",
}
# The paper's traffic settings (ctrail's SceneConfig::SEEN / UNSEEN); only
# highway-v0 takes them, the other scenarios are fixed scenes.
SETTINGS = {
    "seen": {"lanes_count": 4, "vehicles_count": 15, "vehicles_density": 2.0},
    "unseen": {"lanes_count": 5, "vehicles_count": 20, "vehicles_density": 3.0},
}
NEIGHBOURS = 31  # what the planner's world holds beside the ego (docs/ipc.md)
SUCCESS_FDE = 2.0  # SPEC section 9's delta, m


def make_env(scenario: str, setting: str):
    config = {"simulation_frequency": 15, "policy_frequency": 1}
    if scenario == "highway":
        config.update(SETTINGS[setting])
    return gym.make(ENV_IDS[scenario], config=config)


def vehicle_json(v, ident: int) -> dict:
    action = getattr(v, "action", None) or {}
    lane = int(v.lane_index[2]) if v.lane_index else 0
    target = getattr(v, "target_lane_index", None)
    return {
        "id": ident,
        "x": float(v.position[0]),
        "y": float(v.position[1]),
        "heading": float(v.heading),
        "speed": float(v.speed),
        "accel": float(action.get("acceleration", 0.0)),
        "lane": lane,
        "target_lane": int(target[2]) if target else lane,
        "target_speed": float(getattr(v, "target_speed", v.speed)),
    }


class Ids:
    """A stable number per vehicle, kept on the vehicle itself: the order of
    the road's vehicles at reset, then one more for each vehicle that
    appears later (intersection-v0 spawns some)."""

    def __init__(self, vehicles):
        self.next = 0
        for v in vehicles:
            self[v]

    def __getitem__(self, v) -> int:
        if getattr(v, "_ctrail_id", None) is None:
            v._ctrail_id = self.next
            self.next += 1
        return v._ctrail_id


def observation(env, ids: Ids, scenario: str, sequence: int, time: float) -> dict:
    u = env.unwrapped
    ego = u.vehicle
    lane = u.road.network.get_lane(ego.lane_index)
    others = [v for v in u.road.vehicles if v is not ego]
    others.sort(key=lambda v: (float(((v.position - ego.position) ** 2).sum()), ids[v]))
    chosen = sorted(others[:NEIGHBOURS], key=lambda v: ids[v])
    lanes = 0
    if scenario == "highway":
        lanes = int(u.config["lanes_count"])
    else:
        lanes = len(u.road.network.all_side_lanes(ego.lane_index))
    return {
        "sequence": sequence,
        "time": time,
        "road": {
            "scenario": SCENARIO_NAMES[scenario],
            "lanes": lanes,
            "speed_limit": float(lane.speed_limit),
            "length": float(lane.length),
        },
        "ego": vehicle_json(ego, ids[ego]),
        "neighbours": [vehicle_json(v, ids[v]) for v in chosen],
    }


def reference_env(scenario: str, setting: str, seed: int):
    """The same scene with the ego driven by highway-env's IDM driver."""
    env = make_env(scenario, setting)
    env.reset(seed=seed)
    u = env.unwrapped
    ego = u.vehicle
    driver = IDMVehicle.create_from(ego)
    if hasattr(ego, "route"):
        driver.route = list(ego.route) if ego.route else ego.route
    u.road.vehicles[u.road.vehicles.index(ego)] = driver
    u.controlled_vehicles = [driver]
    u.action_type.controlled_vehicle = driver
    return env


class Bridge:
    """`ctrail bridge` as a subprocess: a JSON line out, a JSON line back."""

    def __init__(self, command: list[str]):
        self.proc = subprocess.Popen(
            command,
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            bufsize=1,
        )

    def ask(self, request: dict) -> dict:
        assert self.proc.stdin and self.proc.stdout
        try:
            self.proc.stdin.write(json.dumps(request) + "\n")
            self.proc.stdin.flush()
        except BrokenPipeError:
            raise RuntimeError(f"ctrail bridge stopped: {self.stderr()}") from None
        line = self.proc.stdout.readline()
        if not line:
            raise RuntimeError(f"ctrail bridge stopped answering: {self.stderr()}")
        return json.loads(line)

    def stderr(self) -> str:
        if self.proc.poll() is None:
            return "(still running)"
        return (self.proc.stderr.read() if self.proc.stderr else "").strip()

    def close(self) -> str:
        if self.proc.stdin:
            self.proc.stdin.close()
        try:
            self.proc.wait(timeout=30)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        return (self.proc.stderr.read() if self.proc.stderr else "").strip()


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", choices=sorted(ENV_IDS), default="highway")
    parser.add_argument("--setting", choices=sorted(SETTINGS), default="seen")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--steps", type=int, default=10)
    parser.add_argument("--ctrail", default=str(ROOT / "target" / "release" / "ctrail"))
    parser.add_argument("--out", default="out/highway-env")
    parser.add_argument("bridge_flags", nargs="*", help="flags for `ctrail bridge` (after --)")
    args = parser.parse_args(argv)

    env = make_env(args.scenario, args.setting)
    env.reset(seed=args.seed)
    reference = reference_env(args.scenario, args.setting, args.seed)
    u = env.unwrapped
    ids = Ids(u.road.vehicles)
    actions = u.action_type.actions_indexes  # name -> index
    idle = actions["IDLE"]
    command = [args.ctrail, "bridge", "--seed", str(args.seed), *args.bridge_flags]
    try:
        bridge = Bridge(command)
    except OSError as e:
        print(f"error: cannot start {command[0]}: {e}", file=sys.stderr)
        return 2

    steps = []
    reward = None
    print(f"ctrail drives {ENV_IDS[args.scenario]} ({args.setting}), seed {args.seed}, {args.steps} steps")
    print("step  action       executed      C_t  reward  crashed  |ego-ref| m")
    crashed = off_road = False
    try:
        for step in range(args.steps):
            obs = observation(env, ids, args.scenario, step, float(step))
            answer = bridge.ask({"observation": obs, "reward": reward, "reset": step == 0})
            ok = answer.get("ok")
            planned = ok["action"] if ok else None
            # An action the environment lacks (intersection-v0 is
            # longitudinal only) or a refused request runs IDLE.
            executed = planned if planned in actions else "IDLE"
            _, r, terminated, truncated, info = env.step(actions.get(executed, idle))
            reference.step(reference.unwrapped.action_type.actions_indexes.get("IDLE", 1))
            reward = min(1.0, max(0.0, float(r)))
            ego = u.vehicle
            ref = reference.unwrapped.vehicle
            gap = math.dist(ego.position, ref.position)
            crashed |= bool(ego.crashed)
            off_road |= not ego.on_road
            steps.append({
                "step": step,
                "observation": obs,
                "answer": answer,
                "planned": planned,
                "executed": executed,
                "reward": reward,
                "crashed": bool(ego.crashed),
                "on_road": bool(ego.on_road),
                "ego": [float(ego.position[0]), float(ego.position[1])],
                "reference": [float(ref.position[0]), float(ref.position[1])],
            })
            c_t = f"{ok['c_t']:.3f}" if ok else "  n/a"
            print(f"{step:>4}  {str(planned):<11}  {executed:<11}  {c_t}  {reward:6.3f}  "
                  f"{str(bool(ego.crashed)):<7}  {gap:10.2f}")
            if terminated or truncated or ego.crashed:
                break
    except (RuntimeError, json.JSONDecodeError) as e:
        print(f"error: {e}", file=sys.stderr)
        bridge.close()
        return 1
    summary = bridge.close()

    gaps = [math.dist(s["ego"], s["reference"]) for s in steps]
    ade = sum(gaps) / len(gaps) if gaps else None
    fde = gaps[-1] if gaps else None
    success = (not crashed and not off_road and fde is not None and fde <= SUCCESS_FDE)
    result = {
        "scenario": args.scenario,
        "env": ENV_IDS[args.scenario],
        "setting": args.setting,
        "seed": args.seed,
        "highway_env": getattr(highway_env, "__version__", "unknown"),
        "command": command,
        "bridge": summary,
        "steps": steps,
        "crashed": crashed,
        "off_road": off_road,
        "ade": ade,
        "fde": fde,
        "success": success,
    }
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "drive.json").write_text(json.dumps(result, indent=1))
    fmt = lambda v: "n/a" if v is None else f"{v:.3f} m"  # noqa: E731
    print(f"ADE      {fmt(ade)}  (against highway-env's IDM driver from the same seed, SPEC section 9)")
    print(f"FDE      {fmt(fde)}")
    print(f"success  {'yes' if success else 'no'}")
    print(f"bridge   {summary}")
    print(f"wrote    {out / 'drive.json'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
