"""ctrail's shared-memory interface for Python controllers.

ctypes mirrors of `ObservationMsg` and `PlanMsg` (the payloads of
`ctrail serve`'s two iceoryx2 services), their code tables, and a `Link`
that opens the services with the planner's quality of service. Everything
here follows docs/ipc.md, the interface control document; the layouts are
checked against the Rust side in CI (tests/test_layout.py reads the
ctrail_layout.json that a Rust test writes).

    pip install iceoryx2==0.10.0

Units are SI (m, m/s, m/s^2, rad, s); positions are in the road frame
(x along the road, y to the right of it, lane 0 the leftmost).
"""
from __future__ import annotations

import ctypes
import os
import struct
import time
from dataclasses import dataclass

import iceoryx2 as iox2

# --- services, QoS, prefix (docs/ipc.md, "Services") -----------------------
OBSERVATION_SERVICE = "ctrail/observation"
PLAN_SERVICE = "ctrail/plan"
DEFAULT_PREFIX = "ctrail_"
HISTORY = 1
BUFFER = 2

# --- capacities ------------------------------------------------------------
NEIGHBOURS = 31
PREDICTED = 5
ACTION_COUNT = 5

# --- code tables -------------------------------------------------------------
ACTIONS = ["LANE_LEFT", "IDLE", "LANE_RIGHT", "FASTER", "SLOWER"]
# The same actions as the core's serde form spells them (run.json, plan_dict).
ACTION_VARIANTS = ["LaneLeft", "Idle", "LaneRight", "Faster", "Slower"]
SCENARIOS = ["highway", "merge", "roundabout", "intersection"]
RULES = ["TrustPuct", "Ucb1"]
DEGRADATIONS = [None, "NoValidAnswer", "LowTrust", "DeadlineMissed"]
# PlanMsg.shield: the RSS shield off, on, on with every action vetoed (SPEC §11).
SHIELDS = ["off", "on", "all_vetoed"]
# VetoMsg.reason; the core's serde form capitalises them ("Creates").
VETO_REASONS = ["creates", "worsens", "collides"]
STATUS_PLANNED, STATUS_RESENT, STATUS_REFUSED = 0, 1, 2
STATUSES = ["planned", "resent", "refused"]
REASONS = {
    1: "unknown_code",
    2: "over_capacity",
    3: "not_a_flag",
    4: "reserved_not_zero",
    5: "invalid",
    6: "sequence_backwards",
    7: "sequence_reused",
    8: "world_model",
    9: "planner",
    10: "superseded",
}
# With reason "invalid": what the core's validation found (0: none).
PROBLEMS = {1: "non_finite", 2: "below_range", 3: "above_range", 4: "repeated_id"}
# A vehicle's fields in the order of their codes (the core's VehicleField).
VEHICLE_FIELDS = ["id", "x", "y", "heading", "speed", "accel", "lane", "target_lane", "target_speed"]
FIELDS = {
    0: "observation",
    1: "episode",
    2: "sequence",
    3: "timestamp_ns",
    4: "time",
    5: "reward",
    6: "has_reward",
    7: "neighbour_count",
    8: "reserved",
    16: "road.scenario",
    17: "road.lanes",
    18: "road.reserved",
    19: "road.speed_limit",
    20: "road.length",
    **{32 + k: f"ego.{f}" for k, f in enumerate(VEHICLE_FIELDS)},
    **{48 + k: f"neighbours[].{f}" for k, f in enumerate(VEHICLE_FIELDS)},
}


# --- payloads (docs/ipc.md, "ObservationMsg" and "PlanMsg") ------------------
class VehicleMsg(ctypes.Structure):
    _fields_ = [
        ("id", ctypes.c_uint32),
        ("lane", ctypes.c_int32),
        ("target_lane", ctypes.c_int32),
        ("x", ctypes.c_float),
        ("y", ctypes.c_float),
        ("heading", ctypes.c_float),
        ("speed", ctypes.c_float),
        ("accel", ctypes.c_float),
        ("target_speed", ctypes.c_float),
    ]

    @staticmethod
    def type_name() -> str:
        return "ctrail::VehicleMsg/1"


class RoadMsg(ctypes.Structure):
    _fields_ = [
        ("scenario", ctypes.c_uint8),
        ("lanes", ctypes.c_uint8),
        ("reserved", ctypes.c_uint8 * 2),
        ("speed_limit", ctypes.c_float),
        ("length", ctypes.c_float),
    ]

    @staticmethod
    def type_name() -> str:
        return "ctrail::RoadMsg/1"


class ObservationMsg(ctypes.Structure):
    _fields_ = [
        ("episode", ctypes.c_uint64),
        ("sequence", ctypes.c_uint64),
        ("timestamp_ns", ctypes.c_uint64),
        ("time", ctypes.c_float),
        ("reward", ctypes.c_float),
        ("has_reward", ctypes.c_uint8),
        ("neighbour_count", ctypes.c_uint8),
        ("reserved", ctypes.c_uint8 * 2),
        ("road", RoadMsg),
        ("ego", VehicleMsg),
        ("neighbours", VehicleMsg * NEIGHBOURS),
    ]

    @staticmethod
    def type_name() -> str:
        return "ctrail::ObservationMsg/2"


class RootMsg(ctypes.Structure):
    _fields_ = [("visits", ctypes.c_uint32), ("q", ctypes.c_float), ("prior", ctypes.c_float)]

    @staticmethod
    def type_name() -> str:
        return "ctrail::RootMsg/1"


class PoseMsg(ctypes.Structure):
    _fields_ = [
        ("action", ctypes.c_uint8),
        ("in_tree", ctypes.c_uint8),
        ("reserved", ctypes.c_uint8 * 2),
        ("x", ctypes.c_float),
        ("y", ctypes.c_float),
        ("heading", ctypes.c_float),
    ]

    @staticmethod
    def type_name() -> str:
        return "ctrail::PoseMsg/1"


class VetoMsg(ctypes.Structure):
    _fields_ = [
        ("action", ctypes.c_uint8),
        ("reason", ctypes.c_uint8),
        ("reserved", ctypes.c_uint8 * 2),
        ("vehicle", ctypes.c_uint32),
        ("gap_lon", ctypes.c_float),
        ("d_lon", ctypes.c_float),
        ("gap_lat", ctypes.c_float),
        ("d_lat", ctypes.c_float),
    ]

    @staticmethod
    def type_name() -> str:
        return "ctrail::VetoMsg/1"


class PlanMsg(ctypes.Structure):
    _fields_ = [
        ("episode", ctypes.c_uint64),
        ("sequence", ctypes.c_uint64),
        ("observation", ctypes.c_uint64),
        ("cycle", ctypes.c_uint64),
        ("planning_time_ns", ctypes.c_uint64),
        ("status", ctypes.c_uint8),
        ("reason", ctypes.c_uint8),
        ("problem", ctypes.c_uint8),
        ("field", ctypes.c_uint8),
        ("index", ctypes.c_uint8),
        ("action", ctypes.c_uint8),
        ("rule", ctypes.c_uint8),
        ("degraded", ctypes.c_uint8),
        ("predicted_count", ctypes.c_uint8),
        ("deadline_missed", ctypes.c_uint8),
        ("shield", ctypes.c_uint8),
        ("veto_count", ctypes.c_uint8),
        ("c_t", ctypes.c_float),
        ("refused_expansions", ctypes.c_uint32),
        ("simulations", ctypes.c_uint32),
        ("prior", ctypes.c_float * ACTION_COUNT),
        ("root", RootMsg * ACTION_COUNT),
        ("predicted", PoseMsg * PREDICTED),
        ("vetoes", VetoMsg * ACTION_COUNT),
    ]

    @staticmethod
    def type_name() -> str:
        return "ctrail::PlanMsg/3"


PAYLOADS = [VehicleMsg, RoadMsg, ObservationMsg, RootMsg, PoseMsg, VetoMsg, PlanMsg]


# --- writing an observation -------------------------------------------------
def _vehicle(slot: VehicleMsg, v: dict) -> None:
    for name in VEHICLE_FIELDS:
        setattr(slot, name, v[name])


def observation_msg(episode: int, observation: dict, timestamp_ns: int,
                    reward: float | None) -> ObservationMsg:
    """The message of `observation`, a dict in the core's serde form (the
    JSON `ctrail bridge` reads: sequence, time, road {scenario, lanes,
    speed_limit, length}, ego and neighbours {id, x, y, heading, speed,
    accel, lane, target_lane, target_speed}); `scenario` may be the
    Rust enum's name ("Highway") or the lower-case one."""
    neighbours = observation["neighbours"]
    if len(neighbours) > NEIGHBOURS:
        raise ValueError(f"{len(neighbours)} neighbours, at most {NEIGHBOURS} fit")
    m = ObservationMsg()  # zeroed: reserved bytes and unused slots are 0
    m.episode = episode
    m.sequence = observation["sequence"]
    m.timestamp_ns = timestamp_ns
    m.time = observation["time"]
    m.has_reward = 0 if reward is None else 1
    m.reward = 0.0 if reward is None else reward
    m.neighbour_count = len(neighbours)
    road = observation["road"]
    m.road.scenario = SCENARIOS.index(road["scenario"].lower())
    m.road.lanes = road["lanes"]
    m.road.speed_limit = road["speed_limit"]
    m.road.length = road["length"]
    _vehicle(m.ego, observation["ego"])
    for slot, v in zip(m.neighbours, neighbours):
        _vehicle(slot, v)
    return m


# --- reading a plan ---------------------------------------------------------
@dataclass
class Refusal:
    """Why the planner refused an observation (and, for an invalid value,
    the problem), and which field."""
    reason: str
    problem: str | None
    field: str
    index: int

    def __str__(self) -> str:
        field = self.field.replace("[]", f"[{self.index}]")
        return f"{field}: {self.problem or self.reason}"


def refusal_of(p: PlanMsg) -> Refusal | None:
    """The refusal a plan message carries (None when it carries a plan)."""
    if p.status != STATUS_REFUSED:
        return None
    problem = None if p.problem == 0 else PROBLEMS.get(p.problem, f"unknown problem {p.problem}")
    return Refusal(REASONS.get(p.reason, f"unknown reason {p.reason}"), problem,
                   FIELDS.get(p.field, f"unknown field {p.field}"), p.index)


def plan_dict(p: PlanMsg) -> dict:
    """The plan a message carries, in the core `Plan`'s serde form (the
    names `ctrail run` writes in run.json)."""
    if p.status not in (STATUS_PLANNED, STATUS_RESENT):
        raise ValueError(f"not a plan: status {p.status} ({refusal_of(p)})")
    return {
        "cycle": p.cycle,
        "observation": p.observation,
        "action": ACTION_VARIANTS[p.action],
        "c_t": p.c_t,
        "rule": RULES[p.rule],
        "degraded": DEGRADATIONS[p.degraded],
        "prior": list(p.prior),
        "root": [{"visits": r.visits, "q": r.q, "prior": r.prior} for r in p.root],
        "predicted": [
            {"action": ACTION_VARIANTS[s.action], "pose": {"x": s.x, "y": s.y, "heading": s.heading},
             "in_tree": bool(s.in_tree)}
            for s in p.predicted[: p.predicted_count]
        ],
        "refused_expansions": p.refused_expansions,
        "simulations": p.simulations,
        "shield": shield_dict(p),
    }


def shield_dict(p: PlanMsg) -> dict | None:
    """The RSS shield's report a plan message carries, in the core
    `ShieldReport`'s serde form (None with the shield off)."""
    if SHIELDS[p.shield] == "off":
        return None
    return {
        "vetoes": [
            {"action": ACTION_VARIANTS[v.action], "vehicle": v.vehicle,
             "reason": VETO_REASONS[v.reason].capitalize(),
             "check": {"d_lon": v.d_lon, "d_lat": v.d_lat,
                       "gap_lon": v.gap_lon, "gap_lat": v.gap_lat}}
            for v in p.vetoes[: p.veto_count]
        ],
        "all_vetoed": SHIELDS[p.shield] == "all_vetoed",
    }


def f32_bits(x: float) -> int:
    """The bits of `x` rounded to f32 (how two floats are compared bit
    for bit)."""
    return struct.unpack("<I", struct.pack("<f", x))[0]


def fresh_episode_id() -> int:
    """A random 64-bit episode id: a new one for every episode."""
    return int.from_bytes(os.urandom(8), "little")


# --- the link ------------------------------------------------------------------
class Link:
    """A node and ctrail's two services, opened (or created) as
    `ctrail serve` opens them: same prefix, root, history and buffer."""

    def __init__(self, prefix: str = DEFAULT_PREFIX, root: str | None = None,
                 name: str = "ctrail-python"):
        iox2.set_log_level_from_env_or(iox2.LogLevel.Error)
        config = iox2.config.default()
        config.global_cfg.prefix = iox2.FileName.new(prefix)
        if root is not None:
            config.global_cfg.root_path = iox2.Path.new(root if root.endswith("/") else root + "/")
        self.node = (iox2.NodeBuilder.new().name(iox2.NodeName.new(name)).config(config)
                     .signal_handling_mode(iox2.SignalHandlingMode.Disabled)
                     .create(iox2.ServiceType.Ipc))
        self.observations = self._service(OBSERVATION_SERVICE, ObservationMsg)
        self.plans = self._service(PLAN_SERVICE, PlanMsg)
        self.publisher = self.observations.publisher_builder().create()
        self.subscriber = self.plans.subscriber_builder().create()

    def _service(self, name: str, payload):
        return (self.node.service_builder(iox2.ServiceName.new(name))
                .publish_subscribe(payload)
                .history_size(HISTORY)
                .subscriber_max_buffer_size(BUFFER)
                .open_or_create())

    def planners(self) -> int:
        """Planners subscribed to the observation service."""
        return self.observations.dynamic_config.number_of_subscribers

    def publish(self, msg: ObservationMsg) -> None:
        self.publisher.send_copy(msg)

    def connect(self) -> None:
        """Hands a planner that subscribed since the last send the history."""
        self.publisher.update_connections()

    def plans_waiting(self) -> list[PlanMsg]:
        """Every plan message waiting, copied out of shared memory."""
        out = []
        while True:
            sample = self.subscriber.receive()
            if sample is None:
                return out
            out.append(PlanMsg.from_buffer_copy(sample.payload().contents))
            sample.delete()

    def close(self) -> None:
        """Releases the ports, then the node (removed when the last
        reference to it goes)."""
        for port in (self.publisher, self.subscriber):
            port.delete()
        self.observations = self.plans = self.node = None


def wait_for_answer(link: Link, episode: int, sequence: int, timeout: float,
                    resend: ObservationMsg | None = None,
                    resend_every: float = 2.0) -> tuple[PlanMsg | None, list[PlanMsg]]:
    """Waits up to `timeout` s for the answer to observation `sequence` of
    `episode` (a plan or a refusal); every other message received is
    returned beside it (another episode's, an old one). Re-sends `resend`
    every `resend_every` s, in case the planner missed it."""
    start = last = time.monotonic()
    others: list[PlanMsg] = []
    while time.monotonic() - start < timeout:
        for p in link.plans_waiting():
            if p.episode == episode and p.observation == sequence:
                return p, others
            others.append(p)
        link.connect()
        if resend is not None and time.monotonic() - last > resend_every:
            link.publish(resend)
            last = time.monotonic()
        time.sleep(0.0002)
    return None, others

