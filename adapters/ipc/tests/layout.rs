//! The wire format as data: every payload's iceoryx2 type name, size,
//! alignment and fields (offset, size, type), the services' names and
//! quality of service, and every code table, written as JSON to
//! `adapters/python/ctrail_layout.json`. Clients in other languages check
//! their mirrors against that file (`adapters/python/tests/test_layout.py`
//! does, in CI); this test fails when the committed file is not what the
//! Rust types say. After a deliberate change of the format, rewrite it:
//! `CTRAIL_WRITE_LAYOUT=1 cargo test -p ctrail-ipc --test layout`.
#![allow(clippy::unwrap_used, clippy::indexing_slicing)]

use core::mem::{align_of, offset_of, size_of, size_of_val};
use ctrail_core::Action;
use ctrail_core::observation::Scenario;
use ctrail_core::shield::VetoReason;
use ctrail_ipc::link::{BUFFER, DEFAULT_PREFIX, HISTORY, OBSERVATION_SERVICE, PLAN_SERVICE};
use ctrail_ipc::msg::{
    NEIGHBOURS, ObservationMsg, PREDICTED, PlanMsg, PoseMsg, RoadMsg, RootMsg, VehicleMsg, VetoMsg,
};
use ctrail_ipc::{Field, Problem, Reason, Status};
use iceoryx2::prelude::ZeroCopySend;
use iceoryx2::service::static_config::message_type_details::{TypeDetail, TypeVariant};
use serde_json::{Value, json};
use std::path::PathBuf;

/// A type's name without its module path: `RoadMsg`, `[VehicleMsg; 31]`.
fn short(name: &str) -> String {
    let mut out = String::new();
    let mut word = String::new();
    for c in name.chars().chain(std::iter::once(' ')) {
        if c.is_alphanumeric() || c == '_' || c == ':' {
            word.push(c);
        } else {
            out.push_str(word.rsplit("::").next().unwrap_or(&word));
            word.clear();
            out.push(c);
        }
    }
    out.trim_end().to_owned()
}

fn type_of<T>(_: &T) -> String {
    short(std::any::type_name::<T>())
}

/// One payload: its iceoryx2 type name (as iceoryx2 records it for a
/// service), size, alignment and fields.
fn payload<T: ZeroCopySend + core::fmt::Debug>(fields: Vec<Value>) -> Value {
    let detail = TypeDetail::new::<T>(TypeVariant::FixedSize);
    let covered: usize = fields
        .iter()
        .map(|f| f["size"].as_u64().unwrap() as usize)
        .sum();
    assert_eq!(
        covered,
        size_of::<T>(),
        "{}: the fields must cover every byte (padding is explicit)",
        std::any::type_name::<T>()
    );
    json!({
        "type_name": detail.type_name().to_string(),
        "size": size_of::<T>(),
        "align": align_of::<T>(),
        "fields": fields,
    })
}

macro_rules! fields {
    ($t:ident, $value:expr; $($f:ident),* $(,)?) => {{
        let v: $t = $value;
        vec![$(json!({
            "name": stringify!($f),
            "offset": offset_of!($t, $f),
            "size": size_of_val(&v.$f),
            "type": type_of(&v.$f),
        })),*]
    }};
}

/// A stable name of a problem, for the table.
fn problem_name(p: Problem) -> &'static str {
    match p {
        Problem::NonFinite => "non_finite",
        Problem::BelowRange => "below_range",
        Problem::AboveRange => "above_range",
        Problem::RepeatedId => "repeated_id",
    }
}

fn layout() -> Value {
    let observation = ObservationMsg::new(0, &Default::default(), 0, None).unwrap();
    let plan = PlanMsg::refused(
        0,
        0,
        0,
        0,
        ctrail_ipc::Refusal::new(Reason::Planner, Field::Whole),
        core::time::Duration::ZERO,
    );
    let vehicle = fields!(VehicleMsg, VehicleMsg::default();
        id, lane, target_lane, x, y, heading, speed, accel, target_speed);
    let road = fields!(RoadMsg, RoadMsg::default(); scenario, lanes, reserved, speed_limit, length);
    let obs = fields!(ObservationMsg, observation;
        episode, sequence, timestamp_ns, time, reward, has_reward, neighbour_count, reserved,
        road, ego, neighbours);
    let root = fields!(RootMsg, RootMsg::default(); visits, q, prior);
    let pose = fields!(PoseMsg, PoseMsg::default(); action, in_tree, reserved, x, y, heading);
    let veto = fields!(VetoMsg, VetoMsg::default();
        action, reason, reserved, vehicle, gap_lon, d_lon, gap_lat, d_lat);
    let plan = fields!(PlanMsg, plan;
        episode, sequence, observation, cycle, planning_time_ns, status, reason, problem, field,
        index, action, rule, degraded, predicted_count, deadline_missed, shield, veto_count, c_t,
        refused_expansions, simulations, prior, root, predicted, vetoes);
    let codes = |rows: Vec<(String, &str)>| -> Value {
        rows.into_iter()
            .map(|(k, v)| (k, json!(v)))
            .collect::<serde_json::Map<_, _>>()
            .into()
    };
    json!({
        "about": "ctrail's shared-memory wire format (docs/ipc.md); written by adapters/ipc/tests/layout.rs",
        "services": {
            "observation": OBSERVATION_SERVICE,
            "plan": PLAN_SERVICE,
            "default_prefix": DEFAULT_PREFIX,
            "history_size": HISTORY,
            "subscriber_max_buffer_size": BUFFER,
        },
        "capacities": { "neighbours": NEIGHBOURS, "predicted": PREDICTED, "actions": Action::COUNT },
        "payloads": {
            "VehicleMsg": payload::<VehicleMsg>(vehicle),
            "RoadMsg": payload::<RoadMsg>(road),
            "ObservationMsg": payload::<ObservationMsg>(obs),
            "RootMsg": payload::<RootMsg>(root),
            "PoseMsg": payload::<PoseMsg>(pose),
            "VetoMsg": payload::<VetoMsg>(veto),
            "PlanMsg": payload::<PlanMsg>(plan),
        },
        "codes": {
            "action": Action::ALL.map(Action::name),
            "scenario": Scenario::ALL.map(Scenario::name),
            "rule": ["TrustPuct", "Ucb1"],
            "degraded": [None::<&str>, Some("NoValidAnswer"), Some("LowTrust"), Some("DeadlineMissed")],
            "shield": ["off", "on", "all_vetoed"],
            "veto_reason": ([VetoReason::Creates, VetoReason::Worsens, VetoReason::Collides].map(VetoReason::name)),
            "status": codes(
                [(Status::Planned, "planned"), (Status::Resent, "resent")]
                    .into_iter()
                    .map(|(s, n)| (s.code().to_string(), n))
                    .chain(std::iter::once(("2".to_owned(), "refused")))
                    .collect()
            ),
            "reason": codes(Reason::ALL.iter().map(|r| (r.code().to_string(), r.name())).collect()),
            "problem": codes(Problem::ALL.iter().map(|p| (p.code().to_string(), problem_name(*p))).collect()),
            "field": codes(
                Field::table().iter().map(|(c, n)| (c.to_string(), n.as_str())).collect()
            ),
        },
    })
}

#[test]
fn the_committed_layout_json_is_what_the_rust_types_say() {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../python/ctrail_layout.json");
    let text = format!("{}\n", serde_json::to_string_pretty(&layout()).unwrap());
    if std::env::var_os("CTRAIL_WRITE_LAYOUT").is_some() {
        std::fs::write(&path, &text).unwrap();
    }
    let committed = std::fs::read_to_string(&path).unwrap_or_default();
    assert!(
        committed == text,
        "{} is not the current layout; after a deliberate change of the format run \
         `CTRAIL_WRITE_LAYOUT=1 cargo test -p ctrail-ipc --test layout` (and bump the type name)",
        path.display()
    );
}

#[test]
fn type_names_carry_the_version_and_short_names_read_well() {
    let layout = layout();
    assert_eq!(
        layout["payloads"]["ObservationMsg"]["type_name"],
        "ctrail::ObservationMsg/2"
    );
    assert_eq!(
        layout["payloads"]["PlanMsg"]["type_name"],
        "ctrail::PlanMsg/3"
    );
    assert_eq!(
        short("[ctrail_ipc::msg::VehicleMsg; 31]"),
        "[VehicleMsg; 31]"
    );
    assert_eq!(short("u64"), "u64");
    let neighbours = &layout["payloads"]["ObservationMsg"]["fields"][10];
    assert_eq!(neighbours["type"], "[VehicleMsg; 31]");
    assert_eq!(neighbours["offset"], 84);
}
