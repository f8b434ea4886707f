#!/usr/bin/env python3
"""A small MCTS over the real Python highway-env, in rl-agents' style.

The Python peer of ctrail's `plan()` benchmark (issue 4, item 6; the Rust
side is host/benches/planner.rs, the two run side by side in
scripts/bench_planner_vs_python.sh). It times one planning step.

As eleurent/rl-agents' `MCTS.plan` does, every simulation starts from a
deep copy of the environment (`copy.deepcopy(env.unwrapped)`, highway-env's
own `AbstractEnv.__deepcopy__`, which leaves the viewer out) and steps that
copy with the real `env.step` (15 simulation frames at 15 Hz, observation,
reward, termination — the whole highway-v0 step).

The search is the same open-loop tree as ctrail's (keyed by action
history): K simulations; from the root, UCB1 selection (every untried
action first in index order, then `Q/q_scale + c sqrt(ln N / n)`, c = sqrt 2,
`q_scale = sum_{k<depth} gamma^k`) down the tree while children exist; one
expansion; a uniformly random rollout to the cut-off depth; discounted
backpropagation; the final choice by root visits. Defaults: K = 50,
depth 10, gamma 0.99 — ctrail's `SearchConfig` defaults.

Scenes: highway-v0 with lanes_count 4, vehicles_density 2 and
vehicles_count n - 1 (n counts the ego), seeded by `reset(seed=run)`.

Usage:
    SDL_VIDEODRIVER=dummy python3 scripts/mcts_highway_env.py \
        --vehicles 8 16 32 --runs 3 [--json out.json]

Needs `pip install highway-env` (1.12.x, gymnasium 1.x).
"""

from __future__ import annotations

import argparse
import copy
import json
import math
import os
import platform
import random
import statistics
import sys
import time

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
os.environ.setdefault("SDL_AUDIODRIVER", "dummy")
os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")

import gymnasium as gym  # noqa: E402
import highway_env  # noqa: E402,F401  (registers the environments)

ACTIONS = 5  # highway-env's DiscreteMetaAction: LANE_LEFT, IDLE, LANE_RIGHT, FASTER, SLOWER


class Node:
    """A node of the open-loop tree: per-action visits and return sums."""

    __slots__ = ("children", "visits", "returns")

    def __init__(self) -> None:
        self.children: dict[int, Node] = {}
        self.visits = [0] * ACTIONS
        self.returns = [0.0] * ACTIONS

    def ucb1(self, c: float, q_scale: float) -> int:
        for a in range(ACTIONS):
            if self.visits[a] == 0:
                return a
        log_total = math.log(sum(self.visits))
        best, best_score = 0, -math.inf
        for a in range(ACTIONS):
            n = self.visits[a]
            score = self.returns[a] / n / q_scale + c * math.sqrt(log_total / n)
            if score > best_score:
                best, best_score = a, score
        return best


def make_env(vehicles: int, seed: int):
    """highway-v0 with `vehicles` vehicles in all (the ego included)."""
    env = gym.make(
        "highway-v0",
        config={
            "lanes_count": 4,
            "vehicles_count": vehicles - 1,
            "vehicles_density": 2.0,
        },
    )
    env.reset(seed=seed)
    count = len(env.unwrapped.road.vehicles)
    if count != vehicles:
        raise RuntimeError(f"highway-v0 spawned {count} vehicles, wanted {vehicles}")
    return env


def plan(root_env, simulations: int, depth: int, gamma: float, c: float, rng: random.Random):
    """One planning step from `root_env` (an unwrapped highway-env)."""
    q_scale = sum(gamma**k for k in range(depth)) or 1.0
    root = Node()
    env_steps = 0
    copy_time = 0.0
    for _ in range(simulations):
        t = time.perf_counter()
        env = copy.deepcopy(root_env)  # rl-agents: safe_deepcopy_env(state)
        copy_time += time.perf_counter() - t
        node = root
        path: list[tuple[Node, int, float]] = []
        leaf_value = 0.0
        steps = 0
        while steps < depth:
            action = node.ucb1(c, q_scale)
            _, reward, terminated, truncated, _ = env.step(action)
            env_steps += 1
            path.append((node, action, float(reward)))
            steps += 1
            if terminated or truncated:
                break
            child = node.children.get(action)
            if child is not None:
                node = child
                continue
            node.children[action] = Node()
            # Uniform random rollout to the cut-off.
            weight = 1.0
            while steps < depth:
                _, reward, terminated, truncated, _ = env.step(rng.randrange(ACTIONS))
                env_steps += 1
                leaf_value += weight * float(reward)
                if terminated or truncated:
                    break
                weight *= gamma
                steps += 1
            break
        value = leaf_value
        for n, a, r in reversed(path):
            value = r + gamma * value
            n.visits[a] += 1
            n.returns[a] += value
    choice = max(range(ACTIONS), key=lambda a: (root.visits[a], -a))
    return choice, root.visits, env_steps, copy_time


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--vehicles", type=int, nargs="+", default=[8, 16, 32],
                        help="vehicle counts, the ego included (default 8 16 32)")
    parser.add_argument("--runs", type=int, default=3,
                        help="timed planning steps per count, one seeded scene each (default 3)")
    parser.add_argument("--simulations", type=int, default=50, help="K (default 50)")
    parser.add_argument("--depth", type=int, default=10, help="cut-off depth (default 10)")
    parser.add_argument("--gamma", type=float, default=0.99, help="discount (default 0.99)")
    parser.add_argument("--c", type=float, default=math.sqrt(2), help="UCB1 constant (default sqrt 2)")
    parser.add_argument("--seed", type=int, default=1, help="first scene seed (default 1)")
    parser.add_argument("--json", help="also write the results to this file")
    args = parser.parse_args()

    results = []
    print(f"# MCTS over highway-env {getattr(highway_env, '__version__', '?')} "
          f"(gymnasium {gym.__version__}, Python {platform.python_version()}): "
          f"K={args.simulations}, depth={args.depth}, gamma={args.gamma}, UCB1 c={args.c:.3f}, "
          f"deepcopy of the env per simulation", file=sys.stderr)
    for vehicles in args.vehicles:
        times, steps, copies = [], [], []
        for run in range(args.runs):
            seed = args.seed + run
            env = make_env(vehicles, seed)
            rng = random.Random(seed)
            t = time.perf_counter()
            choice, visits, env_steps, copy_time = plan(
                env.unwrapped, args.simulations, args.depth, args.gamma, args.c, rng)
            elapsed = time.perf_counter() - t
            env.close()
            times.append(elapsed)
            steps.append(env_steps)
            copies.append(copy_time)
            print(f"  {vehicles} vehicles, seed {seed}: {elapsed:.3f} s per plan "
                  f"({env_steps} env.step, {1e3 * (elapsed - copy_time) / max(env_steps, 1):.2f} ms each; "
                  f"deepcopy {1e3 * copy_time / args.simulations:.2f} ms each), "
                  f"root visits {visits}, choice {choice}", file=sys.stderr)
        median = statistics.median(times)
        results.append({
            "vehicles": vehicles,
            "runs": args.runs,
            "median_s": median,
            "min_s": min(times),
            "max_s": max(times),
            "times_s": times,
            "env_steps_median": statistics.median(steps),
            "deepcopy_ms_median": 1e3 * statistics.median(copies) / args.simulations,
        })
        print(f"{vehicles} vehicles: median {median:.3f} s per plan over {args.runs} runs", file=sys.stderr)
    out = {
        "highway_env": getattr(highway_env, "__version__", None),
        "gymnasium": gym.__version__,
        "python": platform.python_version(),
        "simulations": args.simulations,
        "depth": args.depth,
        "gamma": args.gamma,
        "c": args.c,
        "lanes": 4,
        "density": 2.0,
        "results": results,
    }
    text = json.dumps(out, indent=2)
    if args.json:
        with open(args.json, "w", encoding="utf-8") as f:
            f.write(text + "\n")
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
