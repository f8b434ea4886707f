//! One runner per fixture kind of SPEC §10 (and ctrail's `parse`). Each
//! reads its `input` and `params`, calls the core, and hands the results to
//! the [`Checker`].

use super::check::{Checker, Failure, Fields, Read, integer, malformed, number};
use ctrail_core::config::Profile;
use ctrail_core::mcts::select::{self, NodeStats};
use ctrail_core::parse::{self, ParseConfig};
use ctrail_core::policy::{self, ActionVotes, DirichletPolicy, PolicyConfig, PriorRule};
use ctrail_core::relation::{self, Pose, RelationConfig};
use ctrail_core::rss::{self, RssConfig, RssState};
use ctrail_core::trust::{self, KinematicState, RelationVotes, TrustConfig, TrustPair};
use ctrail_core::{Action, ActionSet, Relation, VehicleId, metrics};
use serde_json::{Value, json};
use std::path::Path;

type Runner = fn(&Fields<'_>, &Fields<'_>, &mut Checker<'_>) -> Read<()>;

/// The kinds this runner knows.
const KINDS: [(&str, Runner); 11] = [
    ("relation", relation_kind),
    ("commonsense_trust", commonsense_kind),
    ("kinematic_trust", kinematic_kind),
    ("gate", gate_kind),
    ("trust_update", trust_update_kind),
    ("dirichlet", dirichlet_kind),
    ("puct", puct_kind),
    ("metrics", metrics_kind),
    ("parse", parse_kind),
    ("sim_trace", sim_trace_kind),
    ("rss", rss_kind),
];

/// Runs one fixture; an empty list means it passed.
pub fn run(file: &Path, fixture: &Value) -> Vec<Failure> {
    let Some(kind) = fixture.get("kind").and_then(Value::as_str) else {
        return vec![Failure::file(file, "no \"kind\" string".to_owned())];
    };
    let Some((_, runner)) = KINDS.iter().find(|(k, _)| *k == kind) else {
        let known: Vec<&str> = KINDS.iter().map(|(k, _)| *k).collect();
        return vec![Failure::file(
            file,
            format!("unknown kind {kind:?} (known: {})", known.join(", ")),
        )];
    };
    let mut checker = match Checker::new(file, fixture) {
        Ok(c) => c,
        Err(m) => return vec![Failure::file(file, format!("{}: {}", m.field, m.problem))],
    };
    if !fixture.get("input").is_some_and(Value::is_object) {
        return vec![Failure::file(
            file,
            "input: missing or not an object".to_owned(),
        )];
    }
    if fixture
        .get("params")
        .is_some_and(|p| !p.is_object() && !p.is_null())
    {
        return vec![Failure::file(file, "params: not an object".to_owned())];
    }
    let input = Fields::of("input", fixture.get("input"));
    let params = Fields::of("params", fixture.get("params"));
    match runner(&input, &params, &mut checker) {
        Ok(()) => checker.finish(),
        Err(m) => vec![Failure::file(file, format!("{}: {}", m.field, m.problem))],
    }
}

fn err<E: std::fmt::Display>(e: E) -> String {
    e.to_string()
}

fn relation_kind(input: &Fields<'_>, params: &Fields<'_>, check: &mut Checker<'_>) -> Read<()> {
    let ego = input.object("ego")?;
    let other = input.object("other")?;
    let pose = Pose {
        x: ego.f32("x")?,
        y: ego.f32("y")?,
        heading: ego.f32("heading")?,
    };
    let defaults = RelationConfig::default();
    let config = RelationConfig {
        lane_width: params.f32_or("lane_width", defaults.lane_width)?,
        length: params.f32_or("length", defaults.length)?,
    };
    let got = relation::relation(pose, other.f32("x")?, other.f32("y")?, &config).map_err(err);
    check.named("relation", got, Relation::from_exact_name);
    Ok(())
}

fn trust_config(params: &Fields<'_>) -> Read<TrustConfig> {
    let d = TrustConfig::default();
    let weights = match params.get("weights") {
        Some(_) => {
            let w = params.f32_list("weights")?;
            match <[f32; 4]>::try_from(w) {
                Ok(w) => w,
                Err(_) => return malformed(&params.name("weights"), "needs 4 numbers"),
            }
        }
        None => [
            params.f32_or("w1", d.weights[0])?,
            params.f32_or("w2", d.weights[1])?,
            params.f32_or("w3", d.weights[2])?,
            params.f32_or("w4", d.weights[3])?,
        ],
    };
    Ok(TrustConfig {
        alpha_llm: params.f32_or("alpha_llm", d.alpha_llm)?,
        weights,
        lambda_acc: params.f32_or("lambda_acc", d.lambda_acc)?,
        v_max: params.f32_or("v_max", d.v_max)?,
        eta: params.f32_or("eta", d.eta)?,
        kappa: params.f32_or("kappa", d.kappa)?,
        gamma_decay: params.f32_or("gamma_decay", d.gamma_decay)?,
        c0: params.f32_or("c0", d.c0)?,
        kappa_r: params.f32_or("kappa_r", d.kappa_r)?,
    })
}

fn query_count(input: &Fields<'_>) -> Read<u16> {
    let m = input.i64("m")?;
    match u16::try_from(m) {
        Ok(m) if m > 0 => Ok(m),
        _ => malformed(&input.name("m"), "must be an integer from 1 to 65535"),
    }
}

/// A list of at most `m` answers, each a name or `null`.
fn answer_list<'a>(field: &str, value: &'a Value, m: u16) -> Read<Vec<Option<&'a str>>> {
    let list = match value {
        Value::Null => return Ok(Vec::new()),
        Value::Array(list) => list,
        _ => return malformed(field, "not a list or null"),
    };
    if list.len() > usize::from(m) {
        return malformed(field, format!("{} answers for m = {m}", list.len()));
    }
    list.iter()
        .enumerate()
        .map(|(i, a)| match a {
            Value::Null => Ok(None),
            Value::String(s) => Ok(Some(s.as_str())),
            _ => malformed(&format!("{field}[{i}]"), "not a name or null"),
        })
        .collect()
}

fn commonsense_kind(input: &Fields<'_>, params: &Fields<'_>, check: &mut Checker<'_>) -> Read<()> {
    let config = trust_config(params)?;
    let m = query_count(input)?;
    let answers = input.array("answers")?;
    let mut per_vehicle = Vec::with_capacity(answers.len());
    for (i, vehicle) in answers.iter().enumerate() {
        let mut votes = RelationVotes::default();
        for name in answer_list(&format!("input.answers[{i}]"), vehicle, m)?
            .into_iter()
            .flatten()
        {
            if let Some(r) = Relation::from_exact_name(name) {
                votes.add(r);
            }
        }
        per_vehicle.push(trust::commonsense_trust(&votes, m, &config));
    }
    let values: Result<Vec<f32>, String> =
        per_vehicle.into_iter().map(|r| r.map_err(err)).collect();
    check.number(
        "mean",
        values
            .as_ref()
            .map(|v| trust::mean_trust(v))
            .map_err(Clone::clone),
    );
    check.numbers("per_vehicle", values);
    Ok(())
}

fn kinematic_state(fields: &Fields<'_>) -> Read<KinematicState> {
    let lane = fields.i64("lane")?;
    let Ok(lane) = i32::try_from(lane) else {
        return malformed(&fields.name("lane"), "out of range");
    };
    Ok(KinematicState {
        speed: fields.f32("speed")?,
        accel: fields.f32("accel")?,
        heading: fields.f32("heading")?,
        lane,
    })
}

fn kinematic_kind(input: &Fields<'_>, params: &Fields<'_>, check: &mut Checker<'_>) -> Read<()> {
    let config = trust_config(params)?;
    let p = kinematic_state(&input.object("predicted")?)?;
    let o = kinematic_state(&input.object("observed")?)?;
    check.number(
        "c_kin",
        trust::kinematic_trust(&p, &o, &config).map_err(err),
    );
    Ok(())
}

fn gate_kind(input: &Fields<'_>, params: &Fields<'_>, check: &mut Checker<'_>) -> Read<()> {
    let config = trust_config(params)?;
    check.number(
        "c",
        trust::gate(input.f32("c_llm")?, input.f32("c_kin")?, &config).map_err(err),
    );
    Ok(())
}

fn optional_numbers(input: &Fields<'_>, key: &str) -> Read<Vec<Option<f32>>> {
    let name = input.name(key);
    input
        .array(key)?
        .iter()
        .enumerate()
        .map(|(i, v)| {
            if v.is_null() {
                Ok(None)
            } else {
                number(&format!("{name}[{i}]"), v).map(Some)
            }
        })
        .collect()
}

fn trust_update_kind(input: &Fields<'_>, params: &Fields<'_>, check: &mut Checker<'_>) -> Read<()> {
    let config = trust_config(params)?;
    let prev_llm = optional_numbers(input, "prev_llm")?;
    let prev_kin = optional_numbers(input, "prev_kin")?;
    let fresh_llm = input.f32_list("fresh_llm")?;
    let fresh_kin = input.f32_list("fresh_kin")?;
    let mask_name = input.name("mask");
    let mask: Vec<bool> = input
        .array("mask")?
        .iter()
        .enumerate()
        .map(|(i, v)| match v {
            Value::Bool(b) => Ok(*b),
            _ => match integer(&format!("{mask_name}[{i}]"), v) {
                Ok(0) => Ok(false),
                Ok(1) => Ok(true),
                _ => malformed(&format!("{mask_name}[{i}]"), "not a boolean, 0 or 1"),
            },
        })
        .collect::<Read<_>>()?;
    let n = mask.len();
    if [
        prev_llm.len(),
        prev_kin.len(),
        fresh_llm.len(),
        fresh_kin.len(),
    ]
    .iter()
    .any(|&l| l != n)
    {
        return malformed(
            "input",
            "prev_llm, prev_kin, fresh_llm, fresh_kin and mask differ in length",
        );
    }
    let reward = input.f32("reward")?;
    let gamma_t = trust::decay(reward, &config).map_err(err);
    let mut llm = Vec::with_capacity(n);
    let mut kin = Vec::with_capacity(n);
    if let Ok(g) = gamma_t {
        let rows = prev_llm
            .iter()
            .zip(&prev_kin)
            .zip(fresh_llm.iter().zip(&fresh_kin))
            .zip(&mask);
        for (i, (((pl, pk), (fl, fk)), observed)) in rows.enumerate() {
            let prev = match (pl, pk) {
                (Some(l), Some(k)) => Some(TrustPair { llm: *l, kin: *k }),
                (None, None) => None,
                _ => {
                    return malformed(
                        &format!("input.prev_llm[{i}]"),
                        "null in only one of prev_llm and prev_kin",
                    );
                }
            };
            let next = trust::update_pair(
                prev,
                TrustPair { llm: *fl, kin: *fk },
                *observed,
                g,
                config.c0,
            );
            llm.push(next.llm);
            kin.push(next.kin);
        }
    }
    check.numbers("llm", gamma_t.clone().map(|_| llm));
    check.numbers("kin", gamma_t.clone().map(|_| kin));
    check.number("gamma_t", gamma_t);
    Ok(())
}

fn five(field: &str, values: Vec<f32>) -> Read<[f32; 5]> {
    match <[f32; 5]>::try_from(values) {
        Ok(v) => Ok(v),
        Err(v) => malformed(
            field,
            format!("needs 5 values (one per action), has {}", v.len()),
        ),
    }
}

/// The fixture's `params.profile` (SPEC §10: `paper` when missing).
fn fixture_profile(params: &Fields<'_>) -> Read<Profile> {
    match params.get("profile") {
        None | Some(Value::Null) => Ok(Profile::Paper),
        Some(Value::String(name)) => match Profile::from_name(name) {
            Some(p) => Ok(p),
            None => malformed(
                &params.name("profile"),
                format!("unknown profile {name:?} (known: ctrail, paper)"),
            ),
        },
        Some(_) => malformed(&params.name("profile"), "not a profile name"),
    }
}

/// The fixture's optional `input.allowed` action names (all five when missing).
fn allowed_actions(input: &Fields<'_>) -> Read<ActionSet> {
    let Some(value) = input.get("allowed").filter(|v| !v.is_null()) else {
        return Ok(ActionSet::ALL);
    };
    let field = input.name("allowed");
    let Value::Array(names) = value else {
        return malformed(&field, "not a list of action names");
    };
    let mut actions = Vec::with_capacity(names.len());
    for (i, name) in names.iter().enumerate() {
        match name.as_str().and_then(Action::from_name) {
            Some(a) => actions.push(a),
            None => return malformed(&format!("{field}[{i}]"), "not an action name"),
        }
    }
    let set = ActionSet::of(&actions);
    if set.is_empty() {
        return malformed(&field, "offers no action");
    }
    Ok(set)
}

fn dirichlet_kind(input: &Fields<'_>, params: &Fields<'_>, check: &mut Checker<'_>) -> Read<()> {
    let d = PolicyConfig::for_profile(fixture_profile(params)?);
    let config = PolicyConfig {
        eps: params.f32_or("eps", d.eps)?,
        beta: params.f32_or("beta", d.beta)?,
        gamma_diri: params.f32_or("gamma_diri", d.gamma_diri)?,
        prior: PriorRule::Mean,
    };
    let m = query_count(input)?;
    let allowed = allowed_actions(input)?;
    let mut votes = ActionVotes::default();
    for name in answer_list("input.answers", input.required("answers")?, m)?
        .into_iter()
        .flatten()
    {
        if let Some(a) = Action::from_name(name) {
            votes.add(a);
        }
    }
    let trust = input.f32("trust")?;
    let mut policy = match input.get("prev_alpha") {
        None | Some(Value::Null) => DirichletPolicy::new(),
        Some(_) => {
            DirichletPolicy::with_alpha(five("input.prev_alpha", input.f32_list("prev_alpha")?)?)
        }
    };
    let f = policy::action_prior(&votes, m, allowed, &config).map_err(err);
    let target = f
        .clone()
        .and_then(|f| policy::dirichlet_target(&f, trust, &config).map_err(err));
    let alpha = target
        .clone()
        .and_then(|t| policy.update(&t, true, &config).map_err(err));
    let mean = alpha.clone().map(|_| policy.mean());
    check.numbers("f", f.map(Vec::from));
    check.numbers("alpha_target", target.map(Vec::from));
    check.numbers("alpha", alpha.map(Vec::from));
    check.numbers("mean", mean.map(Vec::from));
    Ok(())
}

fn puct_kind(input: &Fields<'_>, params: &Fields<'_>, check: &mut Checker<'_>) -> Read<()> {
    let q = five("input.q", input.f32_list("q")?)?;
    let n_name = input.name("n");
    let n: Vec<u32> = input
        .array("n")?
        .iter()
        .enumerate()
        .map(
            |(i, v)| match integer(&format!("{n_name}[{i}]"), v).map(u32::try_from) {
                Ok(Ok(n)) => Ok(n),
                _ => malformed(&format!("{n_name}[{i}]"), "not a visit count"),
            },
        )
        .collect::<Read<_>>()?;
    let Ok(n) = <[u32; 5]>::try_from(n) else {
        return malformed(&n_name, "needs 5 visit counts");
    };
    let prior = five("input.prior", input.f32_list("prior")?)?;
    let trust = input.f32("trust")?;
    let allowed = allowed_actions(input)?;
    let defaults = select::SearchConfig::for_profile(fixture_profile(params)?);
    let lambda = params.f32_or("lambda", defaults.lambda)?;
    let q_scale = match params.get("q_scale") {
        Some(v) if !v.is_null() => number(&params.name("q_scale"), v)?,
        _ => {
            let depth = match params.get("depth") {
                Some(v) => {
                    u32::try_from(integer(&params.name("depth"), v)?).unwrap_or(defaults.depth)
                }
                None => defaults.depth,
            };
            select::q_scale(params.f32_or("gamma", defaults.gamma)?, depth)
        }
    };
    let weights = select::exploration_weights(defaults.score, &prior, trust, allowed);
    let scores = select::puct_scores(&NodeStats { q, n }, &weights, lambda, q_scale);
    let ties = select::tie_weights(defaults.score, &prior, &weights);
    check.numbers("scores", Ok(Vec::from(scores)));
    check.named(
        "choice",
        Ok(select::puct_choice_among(&scores, &ties, allowed)),
        Action::from_name,
    );
    Ok(())
}

fn points(input: &Fields<'_>, key: &str) -> Read<Vec<[f32; 2]>> {
    let name = input.name(key);
    input
        .array(key)?
        .iter()
        .enumerate()
        .map(|(i, p)| match p.as_array().map(Vec::as_slice) {
            Some([x, y]) => Ok([number(&name, x)?, number(&name, y)?]),
            _ => malformed(&format!("{name}[{i}]"), "not an [x, y] pair"),
        })
        .collect()
}

fn metrics_kind(input: &Fields<'_>, params: &Fields<'_>, check: &mut Checker<'_>) -> Read<()> {
    let planned = points(input, "planned")?;
    let reference = points(input, "reference")?;
    let config = metrics::MetricsConfig {
        delta: params.f32_or("delta", metrics::MetricsConfig::default().delta)?,
        ..metrics::MetricsConfig::default()
    };
    let d = metrics::displacement(&planned, &reference).map_err(err);
    let (collided, off_road) = (input.bool("collided")?, input.bool("off_road")?);
    check.number("ade", d.clone().and_then(|d| d.ade().map_err(err)));
    check.number("fde", d.clone().and_then(|d| d.fde().map_err(err)));
    check.exact(
        "success",
        d.and_then(|d| {
            d.success(collided, off_road, &config)
                .map(Value::Bool)
                .map_err(err)
        }),
    );
    Ok(())
}

fn sim_trace_kind(input: &Fields<'_>, params: &Fields<'_>, check: &mut Checker<'_>) -> Read<()> {
    let input = input
        .map
        .map(|m| Value::Object(m.clone()))
        .unwrap_or(Value::Null);
    let params = params.map.map(|m| Value::Object(m.clone()));
    super::sim_trace::run(&input, params.as_ref(), check)
}

fn rss_state(fields: &Fields<'_>) -> Read<RssState> {
    Ok(RssState {
        x: fields.f32("x")?,
        y: fields.f32("y")?,
        heading: fields.f32("heading")?,
        speed: fields.f32("speed")?,
    })
}

fn rss_kind(input: &Fields<'_>, params: &Fields<'_>, check: &mut Checker<'_>) -> Read<()> {
    let d = RssConfig::default();
    let config = RssConfig {
        rho: params.f32_or("rho", d.rho)?,
        a_acc: params.f32_or("a_acc", d.a_acc)?,
        b_min: params.f32_or("b_min", d.b_min)?,
        b_max: params.f32_or("b_max", d.b_max)?,
        a_lat: params.f32_or("a_lat", d.a_lat)?,
        b_lat: params.f32_or("b_lat", d.b_lat)?,
        mu: params.f32_or("mu", d.mu)?,
        length: params.f32_or("length", d.length)?,
        width: params.f32_or("width", d.width)?,
    };
    let ego = rss_state(&input.object("ego")?)?;
    let other = rss_state(&input.object("other")?)?;
    let got = rss::check(&ego, &other, &config).map_err(err);
    let field = |read: fn(&rss::RssCheck) -> f32| got.as_ref().map(read).map_err(Clone::clone);
    check.number("d_lon", field(|c| c.d_lon));
    check.number("d_lat", field(|c| c.d_lat));
    check.number("gap_lon", field(|c| c.gap_lon));
    check.number("gap_lat", field(|c| c.gap_lat));
    check.exact(
        "dangerous",
        got.as_ref()
            .map(|c| Value::Bool(c.dangerous()))
            .map_err(Clone::clone),
    );
    Ok(())
}

fn vehicle_id(field: &str, v: &Value) -> Read<VehicleId> {
    match integer(field, v).map(VehicleId::try_from) {
        Ok(Ok(id)) => Ok(id),
        _ => malformed(field, "not a vehicle id (0 to 2^32-1)"),
    }
}

fn parse_kind(input: &Fields<'_>, params: &Fields<'_>, check: &mut Checker<'_>) -> Read<()> {
    let reply = input.str("reply")?;
    let ego = vehicle_id(&input.name("ego"), input.required("ego")?)?;
    let neighbours: Vec<VehicleId> = input
        .array("neighbours")?
        .iter()
        .enumerate()
        .map(|(i, v)| vehicle_id(&format!("input.neighbours[{i}]"), v))
        .collect::<Read<_>>()?;
    // A bound that is not a byte count is a broken fixture, not the default.
    let max_reply_bytes = match params.get("max_reply_bytes") {
        None => ParseConfig::default().max_reply_bytes,
        Some(v) => {
            let field = params.name("max_reply_bytes");
            match integer(&field, v).map(usize::try_from) {
                Ok(Ok(max)) => max,
                _ => return malformed(&field, "not a byte count (a non-negative integer)"),
            }
        }
    };
    let config = ParseConfig { max_reply_bytes };
    let parsed = parse::parse_reply::<{ parse::DEFAULT_MAX_TUPLES }>(
        reply.as_bytes(),
        ego,
        &neighbours,
        &config,
    );
    let (reply_error, action, action_error, relations, relation_error, tuple_errors) = match &parsed
    {
        Err(e) => (
            json!(e.name()),
            Value::Null,
            Value::Null,
            json!([]),
            Value::Null,
            json!([]),
        ),
        Ok(r) => (
            Value::Null,
            r.action.map_or(Value::Null, |a| json!(a.name())),
            r.action.err().map_or(Value::Null, |e| json!(e.name())),
            Value::Array(
                r.pairs()
                    .iter()
                    .map(|p| json!([p.vehicle, p.relation.name()]))
                    .collect(),
            ),
            r.relations
                .as_ref()
                .err()
                .map_or(Value::Null, |e| json!(e.name())),
            Value::Array(r.issues.iter().map(|i| json!(i.error.name())).collect()),
        ),
    };
    check.exact("reply_error", Ok(reply_error));
    match check.take("action") {
        Some(Value::Null) | None => {
            if check.expected.get("action").is_some() && !action.is_null() {
                let got = action.to_string();
                check.failures.push(Failure {
                    file: check.file.to_owned(),
                    field: "expected.action".to_owned(),
                    expected: "null".to_owned(),
                    got,
                });
            }
        }
        Some(want) => {
            let want_action = want.as_str().and_then(Action::from_name);
            let got_action = action.as_str().and_then(Action::from_name);
            if want_action.is_none() || want_action != got_action {
                check.failures.push(Failure {
                    file: check.file.to_owned(),
                    field: "expected.action".to_owned(),
                    expected: want.to_string(),
                    got: action.to_string(),
                });
            }
        }
    }
    check.exact("action_error", Ok(action_error));
    check.exact("relation_error", Ok(relation_error));
    check.exact("tuple_errors", Ok(tuple_errors));
    let relations_normalised = normalise_pairs(check.expected.get("relations"));
    let _ = check.take("relations");
    if let Some(want) = relations_normalised {
        match want {
            Some(want) if want == relations => {}
            Some(want) => check.failures.push(Failure {
                file: check.file.to_owned(),
                field: "expected.relations".to_owned(),
                expected: want.to_string(),
                got: relations.to_string(),
            }),
            None => check.failures.push(Failure {
                file: check.file.to_owned(),
                field: "expected.relations".to_owned(),
                expected: "a list of [id, relation] pairs".to_owned(),
                got: String::new(),
            }),
        }
    }
    Ok(())
}

/// The fixture's expected pairs with relation names spelled as SPEC does,
/// so any accepted spelling compares equal. `None` outside: not given;
/// `Some(None)`: given but not a list of pairs.
fn normalise_pairs(want: Option<&Value>) -> Option<Option<Value>> {
    let list = want?.as_array();
    Some(list.and_then(|list| {
        list.iter()
            .map(|p| match p.as_array().map(Vec::as_slice) {
                Some([id, name]) => {
                    let id = id.as_u64()?;
                    let relation = name.as_str().and_then(Relation::from_name)?;
                    Some(json!([id, relation.name()]))
                }
                _ => None,
            })
            .collect::<Option<Vec<_>>>()
            .map(Value::Array)
    }))
}
