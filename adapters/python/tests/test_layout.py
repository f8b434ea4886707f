"""The ctypes mirrors against the Rust types: ctrail_layout.json is
written by adapters/ipc/tests/layout.rs from the Rust payloads (and that
test fails when the committed file is stale), so a mirror that matches
the file matches Rust — names, sizes, alignments, every field's offset,
size and type, the services' settings and every code table."""
import ctypes
import json
import unittest

import support  # noqa: F401  (puts adapters/python on the path)
import ctrail_ipc as ipc

LAYOUT = json.loads((support.PYTHON_DIR / "ctrail_layout.json").read_text())

SCALARS = {
    ctypes.c_uint8: "u8", ctypes.c_uint16: "u16", ctypes.c_uint32: "u32",
    ctypes.c_uint64: "u64", ctypes.c_int32: "i32", ctypes.c_float: "f32",
}


def rust_type(t) -> str:
    """A ctypes type written as the Rust layout names it."""
    if hasattr(t, "_length_"):
        return f"[{rust_type(t._type_)}; {t._length_}]"
    if t in SCALARS:
        return SCALARS[t]
    return t.__name__


class Layout(unittest.TestCase):
    def test_every_payload_matches_the_rust_layout(self):
        self.assertEqual(sorted(LAYOUT["payloads"]), sorted(c.__name__ for c in ipc.PAYLOADS))
        for cls in ipc.PAYLOADS:
            rust = LAYOUT["payloads"][cls.__name__]
            with self.subTest(payload=cls.__name__):
                self.assertEqual(cls.type_name(), rust["type_name"])
                self.assertEqual(ctypes.sizeof(cls), rust["size"])
                self.assertEqual(ctypes.alignment(cls), rust["align"])
                mine = [(name, getattr(cls, name).offset, getattr(cls, name).size, rust_type(t))
                        for name, t in cls._fields_]
                theirs = [(f["name"], f["offset"], f["size"], f["type"]) for f in rust["fields"]]
                self.assertEqual(mine, theirs)

    def test_services_capacities_and_codes_match(self):
        s = LAYOUT["services"]
        self.assertEqual((ipc.OBSERVATION_SERVICE, ipc.PLAN_SERVICE, ipc.DEFAULT_PREFIX),
                         (s["observation"], s["plan"], s["default_prefix"]))
        self.assertEqual((ipc.HISTORY, ipc.BUFFER),
                         (s["history_size"], s["subscriber_max_buffer_size"]))
        c = LAYOUT["capacities"]
        self.assertEqual((ipc.NEIGHBOURS, ipc.PREDICTED, ipc.ACTION_COUNT),
                         (c["neighbours"], c["predicted"], c["actions"]))
        codes = LAYOUT["codes"]
        self.assertEqual(ipc.ACTIONS, codes["action"])
        self.assertEqual(ipc.SCENARIOS, codes["scenario"])
        self.assertEqual(ipc.RULES, codes["rule"])
        self.assertEqual(ipc.DEGRADATIONS, codes["degraded"])
        self.assertEqual(ipc.SHIELDS, codes["shield"])
        self.assertEqual(ipc.VETO_REASONS, codes["veto_reason"])
        self.assertEqual(ipc.STATUSES, [codes["status"][str(k)] for k in range(3)])
        self.assertEqual({str(k): v for k, v in ipc.REASONS.items()}, codes["reason"])
        self.assertEqual({str(k): v for k, v in ipc.PROBLEMS.items()}, codes["problem"])
        self.assertEqual({str(k): v for k, v in ipc.FIELDS.items()}, codes["field"])

    def test_an_observation_is_written_as_the_layout_says(self):
        obs = {"sequence": 7, "time": 1.5,
               "road": {"scenario": "Merge", "lanes": 3, "speed_limit": 30.0, "length": 1000.0},
               "ego": {"id": 1, "x": 2.0, "y": 4.0, "heading": 0.1, "speed": 25.0, "accel": 0.0,
                       "lane": 1, "target_lane": 1, "target_speed": 25.0},
               "neighbours": []}
        m = ipc.observation_msg(0xABCDEF, obs, 99, 0.5)
        raw = bytes(m)
        self.assertEqual(len(raw), 1200)
        self.assertEqual(int.from_bytes(raw[0:8], "little"), 0xABCDEF)
        self.assertEqual(int.from_bytes(raw[8:16], "little"), 7)
        self.assertEqual(raw[32:34], bytes([1, 0]))
        self.assertEqual(raw[36], 1)  # scenario code of merge
        self.assertEqual(ipc.f32_bits(m.ego.heading), ipc.f32_bits(0.1))
        too_many = dict(obs, neighbours=[obs["ego"]] * 32)
        with self.assertRaises(ValueError):
            ipc.observation_msg(1, too_many, 0, None)


if __name__ == "__main__":
    unittest.main()
