//! The built-in offline LLM: a seeded simulation of an LLM that reads the
//! ground-truth relations (SPEC §2 oracle) and its [`Advisor`]'s action
//! from the observation (by default highway-env's human-like driver's; or
//! an expert's, a search over the observed scene), then corrupts them at
//! configured rates, and writes a text reply — so the parser and trust are
//! exercised exactly as with a real model.
//!
//! Corruptions, each drawn independently per reply:
//! - relation errors: each relation is replaced by a random other one with
//!   probability `relation_error_rate`;
//! - the paper's error injection: from cycle `inject_from`, each relation is
//!   replaced by a random wrong one with probability `inject_share`;
//! - action errors: the action is replaced by a random other one with
//!   probability `action_error_rate`;
//! - format errors: with probability `format_error_rate` the reply is one
//!   of the paper's E1–E5 failures (uniformly chosen);
//! - prose: with probability `prose_rate` the answer is wrapped in chat
//!   prose and markdown, as real chat models write.
//!
//! Every draw comes from PCG32 seeded by `(seed, cycle, sample)`, so a run
//! is reproducible sample by sample.

use crate::llm::{LlmAnswer, LlmBackend, LlmCycle, LlmRequest};
use ctrail_core::mcts::select::{SearchConfig, SelectionRule};
use ctrail_core::mcts::tree::{Guidance, Tree};
use ctrail_core::observation::Observation;
use ctrail_core::relation::{self, RelationConfig};
use ctrail_core::rng::{Pcg32, uniform01};
use ctrail_core::sim::World;
use ctrail_core::sim::planning::{reference_step, reference_world, world_from_observation};
use ctrail_core::{Action, Relation};
use rand_core::Rng;
use serde::{Deserialize, Serialize};
use std::fmt::Write;
use std::time::{Duration, Instant};

/// The synthetic LLM's error rates (all probabilities in `[0, 1]`).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct SyntheticConfig {
    /// Seed of every draw.
    pub seed: u64,
    /// Chance that a relation is wrong (default 0.05).
    pub relation_error_rate: f32,
    /// Chance that the action is replaced (default 0.05).
    pub action_error_rate: f32,
    /// Chance that a reply is an E1–E5 failure (default 0.05).
    pub format_error_rate: f32,
    /// Chance that a reply is wrapped in prose and markdown (default 0.3).
    pub prose_rate: f32,
    /// The paper's injection: the first cycle whose relations are corrupted
    /// (`None`: no injection).
    pub inject_from: Option<u64>,
    /// Share of relations the injection replaces (the paper: 0.4).
    pub inject_share: f32,
    /// Simulated latency of one reply.
    pub latency_ms: u64,
    /// Who picks the recommended action.
    pub advisor: Advisor,
}

/// Who picks the synthetic LLM's recommended action, before corruption.
///
/// The default is the human-like driver: cheap enough for debug builds and
/// CI. The expert costs a search per cycle (about 40 ms in release, ten
/// times that in a debug build).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Advisor {
    /// highway-env's human-like driver (IDM with MOBIL) with a collision
    /// lookahead: [`sensible_action`]. Cheap, but short-sighted: its lane
    /// changes and brakings can lead, a few steps on, into traffic it cannot
    /// leave (measured in README, "The planner's behaviour").
    #[default]
    Human,
    /// A driver who thinks ahead: [`expert_action`], a UCB1 search of
    /// `simulations` simulations over the scene as observed.
    Expert {
        /// Simulations of the expert's search (default 200).
        simulations: u32,
    },
}

/// A budget for the expert advisor: four times the planner's `K`.
pub const EXPERT_SIMULATIONS: u32 = 200;

impl Default for SyntheticConfig {
    fn default() -> Self {
        SyntheticConfig {
            seed: 0,
            relation_error_rate: 0.05,
            action_error_rate: 0.05,
            format_error_rate: 0.05,
            prose_rate: 0.3,
            inject_from: None,
            inject_share: 0.4,
            latency_ms: 0,
            advisor: Advisor::default(),
        }
    }
}

/// The offline LLM.
#[derive(Clone, Debug)]
pub struct SyntheticLlm {
    config: SyntheticConfig,
    oracle: RelationConfig,
}

impl SyntheticLlm {
    /// A synthetic LLM with these rates.
    #[must_use]
    pub fn new(config: SyntheticConfig) -> Self {
        SyntheticLlm {
            config,
            oracle: RelationConfig::default(),
        }
    }

    /// The reply of sample `sample` at cycle `cycle`.
    #[must_use]
    pub fn reply<const N: usize>(
        &self,
        observation: &Observation<N>,
        cycle: u64,
        sample: u64,
    ) -> String {
        let advised = self.advice(observation);
        self.reply_advised(observation, cycle, sample, advised)
    }

    /// The action this LLM recommends before any corruption: its
    /// [`Advisor`]'s choice for the observed scene.
    #[must_use]
    pub fn advice<const N: usize>(&self, observation: &Observation<N>) -> Action {
        match self.config.advisor {
            Advisor::Human => sensible_action(observation),
            Advisor::Expert { simulations } => {
                expert_action(observation, simulations, self.config.seed)
            }
        }
    }

    /// [`SyntheticLlm::reply`] with the advice already computed (it is the
    /// same for every sample of a cycle).
    fn reply_advised<const N: usize>(
        &self,
        observation: &Observation<N>,
        cycle: u64,
        sample: u64,
        advised: Action,
    ) -> String {
        let c = &self.config;
        let stream = cycle.wrapping_mul(1_000_003).wrapping_add(sample);
        let mut rng = Pcg32::new(c.seed, stream);
        let injected = c.inject_from.is_some_and(|from| cycle >= from);
        let ego = observation.ego.id;
        let mut relations: Vec<(u32, Relation)> = Vec::with_capacity(observation.neighbours.len());
        for other in &observation.neighbours {
            let truth = relation::relation(observation.ego.pose(), other.x, other.y, &self.oracle)
                .unwrap_or(Relation::Ahead);
            let mut given = truth;
            if chance(&mut rng, c.relation_error_rate)
                || (injected && chance(&mut rng, c.inject_share))
            {
                given = other_relation(&mut rng, truth);
            }
            relations.push((other.id, given));
        }
        let mut action = advised;
        if chance(&mut rng, c.action_error_rate) {
            action = other_action(&mut rng, action);
        }
        let body = if chance(&mut rng, c.format_error_rate) {
            format_error(&mut rng, ego, action, &relations)
        } else {
            answer(ego, action.prompt_name(), &relations)
        };
        if chance(&mut rng, c.prose_rate) {
            wrap_in_prose(&mut rng, &body)
        } else {
            body
        }
    }
}

impl LlmBackend for SyntheticLlm {
    fn name(&self) -> String {
        "synthetic".to_owned()
    }

    fn query(&mut self, request: &LlmRequest<'_>) -> LlmCycle {
        let start = Instant::now();
        let latency = Duration::from_millis(self.config.latency_ms);
        let advised = self.advice(request.observation);
        let answers = (0..request.samples as u64)
            .map(|m| LlmAnswer {
                text: Ok(self.reply_advised(request.observation, request.cycle, m, advised)),
                latency,
                attempts: 1,
                cached: false,
            })
            .collect();
        if !latency.is_zero() {
            std::thread::sleep(latency);
        }
        LlmCycle {
            answers,
            elapsed: start.elapsed(),
            deadline_missed: false,
            faults: Vec::new(),
        }
    }
}

/// A sensible action, as a careful human driver would choose it: what
/// highway-env's human-like driver (IDM with MOBIL, the reference driver of
/// SPEC §9) does from this observation in one policy step, as a meta-action
/// (the lane change MOBIL makes, else `Faster`/`Slower` when IDM's speed
/// changes by over 1 m/s, else `IDLE`) — unless that action, followed by
/// keeping lane and speed for [`LOOKAHEAD_STEPS`] steps, ends in a
/// collision in the observed scene; then the collision-free action with the
/// most reward. Falls back to `IDLE` when the scene cannot be simulated.
#[must_use]
pub fn sensible_action<const N: usize>(observation: &Observation<N>) -> Action {
    let Ok(world) = world_from_observation::<32, 32, N>(observation) else {
        return Action::Idle;
    };
    let human = human_action(&world, observation);
    let outlook = |action: Action| -> Option<f32> {
        let mut trial = world.clone();
        let mut total = 0.0f32;
        for step in 0..LOOKAHEAD_STEPS {
            let out = trial
                .step(if step == 0 { action } else { Action::Idle })
                .ok()?;
            if out.crashed {
                return None;
            }
            total += out.reward;
            if out.terminated || out.truncated {
                break;
            }
        }
        Some(total)
    };
    if outlook(human).is_some() {
        return human;
    }
    let mut best: Option<(Action, f32)> = None;
    for action in Action::ALL {
        if let Some(value) = outlook(action)
            && best.is_none_or(|(_, b)| value > b)
        {
            best = Some((action, value));
        }
    }
    best.map_or(human, |(a, _)| a)
}

/// The expert's action: UCB1 (SPEC §8, depth 10, `gamma` 0.99) with
/// `simulations` simulations over the world built from the observation
/// alone — what the LLM sees, with highway-env's default IDM parameters for
/// the others, not the simulator's true ones. Its rollouts draw from PCG32
/// seeded by `(seed, observation.sequence)`, so the advice is reproducible.
/// Falls back to `IDLE` when the scene cannot be simulated.
#[must_use]
pub fn expert_action<const N: usize>(
    observation: &Observation<N>,
    simulations: u32,
    seed: u64,
) -> Action {
    let Ok(world) = world_from_observation::<32, 32, N>(observation) else {
        return Action::Idle;
    };
    let config = SearchConfig {
        simulations: simulations.max(1),
        ..SearchConfig::default()
    };
    let guidance = Guidance {
        rule: SelectionRule::Ucb1,
        prior: [1.0 / Action::COUNT as f32; Action::COUNT],
        trust: 0.0,
        root: ctrail_core::ActionSet::ALL,
    };
    let mut tree: Box<Tree<EXPERT_NODES>> = Box::default();
    let mut rng = Pcg32::new(seed ^ EXPERT_STREAM, observation.sequence);
    tree.search(&world, &guidance, &config, &mut rng)
        .map_or(Action::Idle, |report| report.choice)
}

/// The expert's arena: one node per simulation is enough up to this budget;
/// beyond it the search goes on without expanding.
const EXPERT_NODES: usize = 1024;

/// Keeps the expert's draws apart from the replies' corruption draws.
const EXPERT_STREAM: u64 = 0x6578_7065_7274;

/// Policy steps the sensible action looks ahead for collisions.
pub const LOOKAHEAD_STEPS: u32 = 3;

/// The reference driver's next move, as a meta-action. The driver keeps
/// the ego's target speed (`IDMVehicle.create_from`), but never a target
/// of 0: a human stops where IDM must, for traffic, and does not choose to
/// stand on an open road. Without that, an ego whose meta-actions had
/// brought its target to 0 (the roundabout's and intersection's grids
/// start at 0) was advised `IDLE` for ever at a standstill (roundabout
/// scene 40 000: stopped from step 4 to the end). Highway grids have no 0:
/// their advice is unchanged.
fn human_action<const N: usize>(world: &World, observation: &Observation<N>) -> Action {
    /// Speed change (m/s) over one step that counts as a speed action.
    const SPEED_STEP: f32 = 1.0;
    let rebuilt = match standing_target(world, observation.ego.target_speed) {
        Some(speed) => {
            let mut wanted = observation.clone();
            wanted.ego.target_speed = speed;
            match world_from_observation::<32, 32, N>(&wanted) {
                Ok(w) => Some(w),
                Err(_) => return Action::Idle,
            }
        }
        None => None,
    };
    let world = rebuilt.as_ref().unwrap_or(world);
    let Ok(mut reference) = reference_world(world) else {
        return Action::Idle;
    };
    reference_step(&mut reference);
    let ego = observation.ego;
    let Some(after) = reference.vehicles().iter().find(|v| v.id == ego.id) else {
        return Action::Idle;
    };
    let target = reference
        .road()
        .index(after.target_lane)
        .map_or(ego.lane, |i| i32::from(i.id));
    let settled = ego.target_lane == ego.lane;
    let change = after.speed - ego.speed;
    if settled && target < ego.lane {
        Action::LaneLeft
    } else if settled && target > ego.lane {
        Action::LaneRight
    } else if change > SPEED_STEP {
        Action::Faster
    } else if change < -SPEED_STEP {
        Action::Slower
    } else {
        Action::Idle
    }
}

/// The target the human-like driver takes instead of the ego's `target`
/// when that is 0: the grid's lowest moving speed (`None`: keep `target`).
fn standing_target(world: &World, target: f32) -> Option<f32> {
    let grid = &world.config().target_speeds;
    (target <= 0.0)
        .then(|| grid.as_slice().iter().copied().find(|&v| v > 0.0))
        .flatten()
}

fn chance<R: Rng>(rng: &mut R, p: f32) -> bool {
    p > 0.0 && uniform01(rng) < p
}

fn pick<R: Rng, T: Copy>(rng: &mut R, items: &[T]) -> Option<T> {
    let n = items.len() as u64;
    if n == 0 {
        return None;
    }
    let index = (u64::from(rng.next_u32()) * n) >> 32;
    items.get(usize::try_from(index).unwrap_or(0)).copied()
}

fn other_relation<R: Rng>(rng: &mut R, truth: Relation) -> Relation {
    let others: Vec<Relation> = Relation::ALL.into_iter().filter(|r| *r != truth).collect();
    pick(rng, &others).unwrap_or(truth)
}

fn other_action<R: Rng>(rng: &mut R, action: Action) -> Action {
    let others: Vec<Action> = Action::ALL.into_iter().filter(|a| *a != action).collect();
    pick(rng, &others).unwrap_or(action)
}

fn tuples(ego: u32, relations: &[(u32, Relation)]) -> String {
    let items: Vec<String> = relations
        .iter()
        .map(|(id, r)| format!("({ego}, {id}, {r})"))
        .collect();
    format!("[{}]", items.join(", "))
}

/// The paper's response format.
fn answer(ego: u32, action: &str, relations: &[(u32, Relation)]) -> String {
    format!("Action: {action}\nRelation: {}", tuples(ego, relations))
}

/// One of the paper's E1–E5 failures, built from this reply's content.
fn format_error<R: Rng>(
    rng: &mut R,
    ego: u32,
    action: Action,
    relations: &[(u32, Relation)],
) -> String {
    match pick(rng, &[1u8, 2, 3, 4, 5]).unwrap_or(1) {
        1 => {
            let pairs: Vec<String> = relations
                .iter()
                .map(|(id, r)| format!("({id}, {r})"))
                .collect();
            format!("{}\n[{}]", action.prompt_name(), pairs.join(", "))
        }
        2 => answer(ego, "Move-Straight", relations),
        3 => {
            let mut text = format!("Action: {}\nRelation: [", action.prompt_name());
            let items: Vec<String> = relations
                .iter()
                .map(|(id, r)| format!("({id}, {ego}, {r})"))
                .collect();
            let _ = write!(text, "{}]", items.join(", "));
            text
        }
        4 => {
            let mut bad = relations.to_vec();
            let shown: Vec<String> = bad
                .iter_mut()
                .enumerate()
                .map(|(i, (id, r))| {
                    if i == 0 {
                        format!("({ego}, {id}, TopLeft)")
                    } else {
                        format!("({ego}, {id}, {r})")
                    }
                })
                .collect();
            format!(
                "Action: {}\nRelation: [{}]",
                action.prompt_name(),
                shown.join(", ")
            )
        }
        _ => {
            let second = other_action(rng, action);
            answer(
                ego,
                &format!("{}, {}", action.prompt_name(), second.prompt_name()),
                relations,
            )
        }
    }
}

fn wrap_in_prose<R: Rng>(rng: &mut R, body: &str) -> String {
    let openings = [
        "Sure! Here is my analysis of the scene.\n\n",
        "Based on the positions and velocities given, here is my answer:\n\n```\n",
        "**Answer**\n\n",
    ];
    let closings = [
        "\n\nThis keeps a safe distance to the surrounding vehicles.",
        "\n```\nLet me know if you need more detail.",
        "\n\nExplanation: the recommended action follows from the gaps (in metres) to the vehicles nearby.",
    ];
    let i = pick(rng, &[0usize, 1, 2]).unwrap_or(0);
    let opening = openings.get(i).copied().unwrap_or("");
    let closing = closings.get(i).copied().unwrap_or("");
    let body = if i == 2 {
        body.replacen("Action:", "**Action:**", 1)
    } else {
        body.to_owned()
    };
    format!("{opening}{body}{closing}")
}

#[cfg(test)]
mod tests {
    use super::*;
    use ctrail_core::parse::{self, ParseConfig, Reply};

    fn scene() -> Observation {
        crate::prompt::paper_example()
    }

    fn parsed(text: &str) -> Reply {
        parse::parse_reply(text.as_bytes(), 659, &[992, 712], &ParseConfig::default()).unwrap()
    }

    #[test]
    fn a_perfect_llm_answers_the_truth() {
        let perfect = SyntheticConfig {
            relation_error_rate: 0.0,
            action_error_rate: 0.0,
            format_error_rate: 0.0,
            prose_rate: 0.0,
            ..SyntheticConfig::default()
        };
        let llm = SyntheticLlm::new(perfect);
        let reply = parsed(&llm.reply(&scene(), 0, 0));
        assert!(reply.is_clean());
        assert_eq!(reply.relation_of(992), Some(Relation::RightAhead));
        assert_eq!(reply.relation_of(712), Some(Relation::Ahead));
        assert_eq!(reply.action, Ok(llm.advice(&scene())));
    }

    #[test]
    fn replies_are_reproducible_and_vary_by_sample() {
        let llm = SyntheticLlm::new(SyntheticConfig {
            relation_error_rate: 0.5,
            ..SyntheticConfig::default()
        });
        assert_eq!(llm.reply(&scene(), 3, 1), llm.reply(&scene(), 3, 1));
        let distinct: std::collections::HashSet<String> =
            (0..20).map(|m| llm.reply(&scene(), 3, m)).collect();
        assert!(distinct.len() > 1);
    }

    #[test]
    fn injection_corrupts_from_its_cycle() {
        let config = SyntheticConfig {
            relation_error_rate: 0.0,
            format_error_rate: 0.0,
            inject_from: Some(4),
            inject_share: 1.0,
            ..SyntheticConfig::default()
        };
        let llm = SyntheticLlm::new(config);
        let before = parsed(&llm.reply(&scene(), 3, 0));
        let after = parsed(&llm.reply(&scene(), 4, 0));
        assert_eq!(before.relation_of(712), Some(Relation::Ahead));
        assert_ne!(after.relation_of(712), Some(Relation::Ahead));
        assert_ne!(after.relation_of(992), Some(Relation::RightAhead));
    }

    #[test]
    fn format_errors_are_the_papers() {
        let llm = SyntheticLlm::new(SyntheticConfig {
            format_error_rate: 1.0,
            prose_rate: 0.0,
            ..SyntheticConfig::default()
        });
        let mut clean = 0;
        for m in 0..40 {
            if parsed(&llm.reply(&scene(), 0, m)).is_clean() {
                clean += 1;
            }
        }
        assert_eq!(clean, 0, "every E1-E5 reply is flagged");
    }

    /// `action`, then keeping lane and speed, stays clear of collisions
    /// for `steps` steps.
    fn assert_stays_clear(obs: &Observation, action: Action, steps: u32) {
        let mut trial: World = world_from_observation(obs).unwrap();
        for step in 0..steps {
            let out = trial
                .step(if step == 0 { action } else { Action::Idle })
                .unwrap();
            assert!(!out.crashed, "{action:?} crashes at step {step}");
        }
    }

    /// [`scene`] with 712 slow, 30 m ahead in the ego's lane, and 992
    /// beside it on the right.
    fn slow_leader_scene() -> Observation {
        let mut obs = scene();
        obs.neighbours[1].x = obs.ego.x + 30.0;
        obs.neighbours[1].speed = 15.0;
        obs.neighbours[0].x = obs.ego.x + 2.0;
        obs
    }

    #[test]
    fn the_expert_is_reproducible_avoids_a_slow_leader_and_uses_a_free_road() {
        let obs = slow_leader_scene();
        let action = expert_action(&obs, 200, 3);
        assert_eq!(action, expert_action(&obs, 200, 3));
        assert_ne!(action, Action::Faster, "it would close on the slow leader");
        assert_stays_clear(&obs, action, 3);
        let mut empty = scene();
        empty.neighbours.clear();
        empty.ego.speed = 20.0;
        empty.ego.target_speed = 20.0;
        assert_eq!(expert_action(&empty, 200, 3), Action::Faster);
        // The configured advisor is the one asked.
        let human = SyntheticLlm::new(SyntheticConfig {
            advisor: Advisor::Human,
            ..SyntheticConfig::default()
        });
        assert_eq!(human.advice(&obs), sensible_action(&obs));
        let expert = SyntheticLlm::new(SyntheticConfig {
            seed: 3,
            advisor: Advisor::Expert { simulations: 200 },
            ..SyntheticConfig::default()
        });
        assert_eq!(expert.advice(&obs), action);
    }

    #[test]
    fn the_sensible_action_keeps_clear_and_uses_a_free_road() {
        let obs = slow_leader_scene();
        let action = sensible_action(&obs);
        assert!(
            matches!(action, Action::Slower | Action::LaneRight),
            "{action:?}"
        );
        // The action it gives stays clear of collisions for the look-ahead.
        assert_stays_clear(&obs, action, LOOKAHEAD_STEPS);
        // Alone on the road, slower than it wants to go: speed up, as IDM does.
        let mut empty = scene();
        empty.neighbours.clear();
        empty.ego.speed = 20.0;
        empty.ego.target_speed = 30.0;
        assert_eq!(sensible_action(&empty), Action::Faster);
    }

    #[test]
    fn a_human_advisor_does_not_choose_to_stand_on_an_open_road() {
        use ctrail_core::observation::Scenario;
        use ctrail_core::sim::planning::observe;
        use ctrail_core::sim::setup::{SceneConfig, spawn_scene};
        // The roundabout's ego, its meta-actions' target brought to 0 and
        // stopped, nobody near: the advice is to move off, not IDLE (the
        // target speed IDMVehicle.create_from would keep).
        let world: World = spawn_scene(Scenario::Roundabout, &SceneConfig::SEEN, 40_000).unwrap();
        let mut obs: Observation = observe(&world, 0).unwrap();
        obs.neighbours.clear();
        obs.ego.speed = 0.0;
        obs.ego.target_speed = 0.0;
        assert_eq!(sensible_action(&obs), Action::Faster);
        // At a moving target the driver keeps it, as before.
        obs.ego.speed = 8.0;
        obs.ego.target_speed = 8.0;
        assert_eq!(sensible_action(&obs), Action::Idle);
    }
}
