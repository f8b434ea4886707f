"""The Python client driving `ctrail serve` over iceoryx2 for whole
episodes, against the Rust side's own episodes:

- on ctrail's compact simulator (the reference controller's vehicle,
  stepped over `ctrail-controller --vehicle-stdio`), a lock-step episode
  of the Python client equals `ctrail-controller`'s bit for bit: every
  action, every plan field, every ego position;
- on the real highway-env, the episode over iceoryx2 equals the one
  adapters/highway_env/drive.py drives over the JSON-lines `ctrail
  bridge`: the same plans from the same observations.

Nothing here asserts a duration: the deadlines are generous so that a
loaded machine changes no bit (an LLM deadline missed would).
"""
import json
import math
import sys
import unittest

import support
import ctrail_ipc as ipc

SEED = "2"  # an episode of 10 steps without a crash


def same_bits(a, b, path="") -> list[str]:
    """Where `a` and `b` differ: floats compared as f32 bits, everything
    else by value (an int and a float of one value count as equal only
    when both are floats' f32)."""
    if isinstance(a, dict) and isinstance(b, dict):
        if sorted(a) != sorted(b):
            return [f"{path}: keys {sorted(a)} != {sorted(b)}"]
        return [d for k in a for d in same_bits(a[k], b[k], f"{path}.{k}")]
    if isinstance(a, list) and isinstance(b, list):
        if len(a) != len(b):
            return [f"{path}: {len(a)} entries != {len(b)}"]
        return [d for k, (x, y) in enumerate(zip(a, b)) for d in same_bits(x, y, f"{path}[{k}]")]
    floats = (float, int)
    if isinstance(a, floats) and isinstance(b, floats) and not isinstance(a, bool) \
            and not isinstance(b, bool) and (isinstance(a, float) or isinstance(b, float)):
        if math.isnan(a) and math.isnan(b):
            return []
        return [] if ipc.f32_bits(a) == ipc.f32_bits(b) else [f"{path}: {a!r} != {b!r}"]
    return [] if a == b else [f"{path}: {a!r} != {b!r}"]


class Episodes(unittest.TestCase):
    def setUp(self):
        self.ns = support.Namespace(self.id().rsplit(".", 1)[-1][:6])
        self.addCleanup(self.ns.close)

    def python_controller(self, *flags: str) -> dict:
        out = self.ns.dir / "python.json"
        support.run([sys.executable, str(support.PYTHON_DIR / "example_controller.py"),
                     "--prefix", self.ns.prefix, "--root", self.ns.root,
                     "--controller", support.binary("ctrail-controller"),
                     "--plan-timeout", "120", "--out", str(out), *flags])
        return json.loads(out.read_text())

    def test_a_lockstep_episode_equals_the_rust_controllers_bit_for_bit(self):
        serve = support.Serve(self.ns, "--seed", SEED, "--deadline", "60")
        try:
            rust_json = self.ns.dir / "rust.json"
            support.run([support.binary("ctrail-controller"), *self.ns.ipc_flags(),
                         "--seed", SEED, "--steps", "10", "--plan-timeout-ms", "120000",
                         "--out", str(rust_json)])
            rust = json.loads(rust_json.read_text())
            py = self.python_controller("--vehicle", "compact", "--seed", SEED, "--steps", "10")
        finally:
            serve.stop()
        self.assertNotEqual(py["episode"], rust["episode"])
        self.assertEqual(len(py["steps"]), 10)
        self.assertEqual(len(rust["steps"]), 10)
        for k, (p, r) in enumerate(zip(py["steps"], rust["steps"])):
            applied = r["applied"][0]
            self.assertEqual(p["status"], "planned", f"step {k}")
            self.assertEqual(ipc.ACTION_VARIANTS[ipc.ACTIONS.index(p["action"])], r["action"],
                             f"step {k}")
            self.assertEqual(same_bits(p["plan"], applied["plan"]), [], f"step {k}")
            self.assertEqual(same_bits(p["ego"], r["ego"]), [], f"step {k}")
            self.assertEqual(same_bits(p["reward"], r["reward"]), [], f"step {k}")
        # Its own answers only: anything else it saw was someone else's.
        for m in py["plans_received"]:
            if m["episode"] != py["episode"]:
                self.assertEqual(m["taken_as"], "foreign")

    def test_highway_env_over_iceoryx2_equals_highway_env_over_the_json_bridge(self):
        steps = "5"
        serve = support.Serve(self.ns, "--seed", "0", "--deadline", "60")
        try:
            py = self.python_controller("--vehicle", "highway-env", "--seed", "0",
                                        "--steps", steps)
        finally:
            serve.stop()
        out = self.ns.dir / "bridge"
        support.run([sys.executable, str(support.ROOT / "adapters" / "highway_env" / "drive.py"),
                     "--seed", "0", "--steps", steps, "--ctrail", support.binary("ctrail"),
                     "--out", str(out), "--", "--deadline", "60"])
        bridge = json.loads((out / "drive.json").read_text())
        self.assertGreater(len(py["steps"]), 0)
        self.assertEqual(len(py["steps"]), len(bridge["steps"]))
        for k, (p, b) in enumerate(zip(py["steps"], bridge["steps"])):
            self.assertEqual(p["status"], "planned", f"step {k}")
            plan = b["answer"]["ok"]["cycle"]["plan"]
            self.assertEqual(same_bits(p["plan"], plan), [], f"step {k}")
            self.assertEqual(p["action"], b["executed"], f"step {k}")
            self.assertEqual(same_bits([p["ego"]["x"], p["ego"]["y"]], b["ego"]), [], f"step {k}")


if __name__ == "__main__":
    unittest.main()
