#!/usr/bin/env python3
"""A lock-step controller in Python, driven by `ctrail serve` over iceoryx2.

    pip install iceoryx2==0.10.0 [highway-env==1.12.2]
    cargo build --release -p ctrail-host -p ctrail-controller
    target/release/ctrail serve &
    python3 adapters/python/example_controller.py --vehicle compact --seed 0 --steps 10
    python3 adapters/python/example_controller.py --vehicle highway-env --seed 0 --steps 10

Each policy step it publishes the vehicle's observation (with a random
episode id of its own and the reward of the step before), waits for the
answer to that very observation (same episode, same sequence number;
anything else on the plan service is someone else's), applies the plan's
meta-action, and steps the vehicle. A refused observation is logged with
its reason and field, and the vehicle keeps its targets (IDLE).

Two vehicles:
- `compact`: ctrail's compact simulator, the very vehicle of the Rust
  reference controller (`ctrail-controller --vehicle-stdio`, a
  subprocess): the episode equals `ctrail-controller`'s bit for bit;
- `highway-env`: the real Python highway-env (1.12.2), its road turned
  into ctrail's observation as adapters/highway_env/drive.py does for the
  JSON-lines bridge.

Writes the episode as JSON (--out): per step the action, the status, the
whole plan (the core `Plan`'s field names), the refusal if any, the
reward and the ego after the step; and every plan message received.
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[1]
sys.path.insert(0, str(HERE))

import ctrail_ipc as ipc  # noqa: E402


class CompactVehicle:
    """ctrail's compact simulator, stepped over `ctrail-controller
    --vehicle-stdio`'s JSON lines."""

    def __init__(self, controller: str, scenario: str, seed: int):
        self.proc = subprocess.Popen(
            [controller, "--vehicle-stdio", "--scenario", scenario, "--seed", str(seed)],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True, bufsize=1)

    def _read(self) -> dict:
        line = self.proc.stdout.readline()
        if not line:
            raise RuntimeError("the vehicle process stopped")
        reply = json.loads(line)
        if "error" in reply:
            raise RuntimeError(f"the vehicle refused a command: {reply['error']}")
        return reply

    def reset(self) -> dict:
        return self._read()["observation"]

    def step(self, action: int) -> tuple[float, bool, dict]:
        self.proc.stdin.write(json.dumps({"action": action}) + "\n")
        self.proc.stdin.flush()
        out = self._read()
        return out["reward"], out["ends"], out["observation"]

    def close(self) -> None:
        self.proc.stdin.close()
        self.proc.wait(timeout=30)


class HighwayEnvVehicle:
    """The real highway-env; its road becomes ctrail's observation as
    adapters/highway_env/drive.py builds it for `ctrail bridge`."""

    def __init__(self, scenario: str, seed: int, setting: str = "seen"):
        sys.path.insert(0, str(ROOT / "adapters" / "highway_env"))
        import drive  # noqa: E402  (highway-env and gymnasium load here)

        self.drive = drive
        self.scenario = scenario
        self.env = drive.make_env(scenario, setting)
        self.env.reset(seed=seed)
        u = self.env.unwrapped
        self.ids = drive.Ids(u.road.vehicles)
        self.actions = u.action_type.actions_indexes
        self.sequence = 0

    def observe(self) -> dict:
        return self.drive.observation(self.env, self.ids, self.scenario, self.sequence,
                                      float(self.sequence))

    def reset(self) -> dict:
        return self.observe()

    def step(self, action: int) -> tuple[float, bool, dict]:
        name = ipc.ACTIONS[action]
        # intersection-v0 offers only SLOWER, IDLE and FASTER.
        executed = name if name in self.actions else "IDLE"
        _, r, terminated, truncated, _ = self.env.step(self.actions[executed])
        self.sequence += 1
        ego = self.env.unwrapped.vehicle
        ends = bool(terminated or truncated or ego.crashed)
        return min(1.0, max(0.0, float(r))), ends, self.observe()

    def close(self) -> None:
        self.env.close()


def ego_of(observation: dict) -> dict:
    e = observation["ego"]
    return {k: e[k] for k in ("x", "y", "heading", "speed", "lane")}


def run(args) -> dict:
    episode = args.episode if args.episode is not None else ipc.fresh_episode_id()
    link = ipc.Link(args.prefix, args.root, "ctrail-python-controller")
    start = time.monotonic()
    while link.planners() == 0:
        if time.monotonic() - start > args.connect_timeout:
            raise RuntimeError("no planner subscribed (is `ctrail serve` running with the same "
                               "--ipc-prefix and --ipc-root?)")
        time.sleep(0.001)
    if args.vehicle == "compact":
        vehicle = CompactVehicle(args.controller, args.scenario, args.seed)
    else:
        vehicle = HighwayEnvVehicle(args.scenario, args.seed)
    print(f"ctrail python controller: {args.vehicle} {args.scenario}, seed {args.seed}, "
          f"{args.steps} steps, episode {episode:016x}", flush=True)
    observation = vehicle.reset()
    reward = None
    steps, received = [], []
    clock0 = time.monotonic_ns()
    try:
        for step in range(args.steps):
            msg = ipc.observation_msg(episode, observation, time.monotonic_ns() - clock0, reward)
            link.publish(msg)
            answer, others = ipc.wait_for_answer(link, episode, step, args.plan_timeout, resend=msg)
            for p in others:
                received.append({"episode": p.episode, "sequence": p.sequence,
                                 "observation": p.observation,
                                 "taken_as": "foreign" if p.episode != episode else "old"})
            record = {"step": step, "status": None, "plan": None, "refusal": None}
            action = ipc.ACTIONS.index("IDLE")
            if answer is None:
                record["status"] = "timed_out"
                print(f"timeout  step {step:>3}: no answer in {args.plan_timeout} s; IDLE", flush=True)
            else:
                received.append({"episode": answer.episode, "sequence": answer.sequence,
                                  "observation": answer.observation,
                                  "taken_as": ipc.STATUSES[answer.status]})
                record["status"] = ipc.STATUSES[answer.status]
                refusal = ipc.refusal_of(answer)
                if refusal is None:
                    record["plan"] = ipc.plan_dict(answer)
                    action = answer.action
                    print(f"apply    step {step:>3}: plan {answer.sequence} "
                          f"{ipc.ACTIONS[action]} C_t {answer.c_t:.3f}", flush=True)
                else:
                    record["refusal"] = str(refusal)
                    print(f"refused  step {step:>3}: {refusal}; IDLE", flush=True)
            reward, ends, observation = vehicle.step(action)
            record.update({"action": ipc.ACTIONS[action], "reward": reward,
                           "ego": ego_of(observation)})
            steps.append(record)
            if ends and not args.run_past_end:
                break
    finally:
        vehicle.close()
        link.close()
    return {"episode": episode, "vehicle": args.vehicle, "scenario": args.scenario,
            "seed": args.seed, "steps_asked": args.steps, "steps": steps,
            "plans_received": received}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--vehicle", choices=["compact", "highway-env"], default="compact")
    p.add_argument("--scenario", default="highway", choices=ipc.SCENARIOS)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--steps", type=int, default=10)
    p.add_argument("--episode", type=int, default=None, help="episode id [default: random]")
    p.add_argument("--prefix", default=ipc.DEFAULT_PREFIX, help="iceoryx2 prefix (ctrail serve --ipc-prefix)")
    p.add_argument("--root", default=None, help="iceoryx2 root folder (ctrail serve --ipc-root)")
    p.add_argument("--controller", default=str(ROOT / "target" / "release" / "ctrail-controller"),
                   help="ctrail-controller binary (the compact vehicle)")
    p.add_argument("--plan-timeout", type=float, default=60.0, help="s")
    p.add_argument("--connect-timeout", type=float, default=30.0, help="s")
    p.add_argument("--run-past-end", action="store_true")
    p.add_argument("--out", default="out/python-controller.json")
    args = p.parse_args(argv)
    try:
        result = run(args)
    except (RuntimeError, OSError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, indent=1))
    planned = sum(1 for s in result["steps"] if s["plan"] is not None)
    print(f"done     {len(result['steps'])} steps, {planned} plans applied; wrote {out}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
