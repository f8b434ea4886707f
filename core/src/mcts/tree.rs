//! The fixed-arena, open-loop search tree of paper Algorithm 1 (SPEC §8).
//!
//! A node is an action history from the root; the world model is re-run
//! from the root state along the history in every simulation (open loop),
//! so the tree stores statistics only, never states. Each simulation
//! descends by the selection rule, expands the first missing node, values it
//! by a uniform random rollout to the cut-off, and backs the discounted
//! return up the path. The path lives in a fixed buffer of [`MAX_DEPTH`]
//! entries, nothing recurses, and a full arena only stops expansion (the
//! refusals are counted in the report).

use super::select::{self, FirstPlay, NodeStats, Rollout, SearchConfig, SelectionRule};
use crate::policy::ActionValues;
use crate::relation::Pose;
use crate::{Action, ActionSet, math};
use core::fmt;
use postcard::experimental::max_size::MaxSize;
use rand_core::Rng;
use serde::{Deserialize, Serialize};

/// Default node capacity of the arena: each simulation adds at most one
/// node, so this holds five times SPEC's `K = 50`.
pub const DEFAULT_NODES: usize = 256;
/// Deepest cut-off a search accepts (the size of its path buffer).
pub const MAX_DEPTH: usize = 32;
/// Predicted ego poses a report carries.
pub const PREDICTED_STEPS: usize = 5;

/// What the search needs of a world model: one policy step of the ego's
/// meta-action, and the ego's pose. `Clone` forks it per simulation.
pub trait WorldModel: Clone {
    /// Advances one policy step with the ego executing `action`.
    fn step(&mut self, action: Action) -> Transition;
    /// The ego's pose now.
    fn ego_pose(&self) -> Pose;
    /// The meta-actions the ego has here (the search tries no other).
    fn actions(&self) -> ActionSet {
        ActionSet::ALL
    }
    /// Makes `into` this model one policy step after the ego executes
    /// `action`, in `into`'s own memory: the one-step prediction of
    /// SPEC §6.5 and §11.
    fn predict_into(&self, into: &mut Self, action: Action) -> Transition {
        into.clone_from(self);
        into.step(action)
    }
    /// One policy step of a random rollout, stepped as `rollout` says
    /// ([`SearchConfig::rollout`]); the search calls it for the rollout's
    /// steps only. The default is [`WorldModel::step`], whatever `rollout`
    /// says: a model without a cheaper step stays exact.
    fn rollout_step(&mut self, action: Action, rollout: Rollout) -> Transition {
        let _ = rollout;
        self.step(action)
    }
}

/// The outcome of one policy step of the world model.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Transition {
    /// Step reward in `[0, 1]` (other values are clamped, non-finite ones read as 0).
    pub reward: f32,
    /// Collision, off road or end of episode: the simulation stops here.
    pub terminal: bool,
}

/// Why a search could not run.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SearchError {
    /// `depth` is 0 or above [`MAX_DEPTH`].
    BadDepth,
    /// `simulations` is 0.
    NoSimulations,
    /// The arena cannot hold even the root.
    NoCapacity,
    /// The prior, trust or a search parameter is NaN or infinite.
    NonFinite,
    /// A coarse rollout of 0 frames per step.
    BadRollout,
}

impl fmt::Display for SearchError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            SearchError::BadDepth => write!(f, "search depth must be 1 to {MAX_DEPTH}"),
            SearchError::NoSimulations => f.write_str("a search needs at least one simulation"),
            SearchError::NoCapacity => f.write_str("the node arena cannot hold the root"),
            SearchError::NonFinite => f.write_str("non-finite prior, trust or search parameter"),
            SearchError::BadRollout => f.write_str("a coarse rollout needs at least one frame"),
        }
    }
}

/// Statistics of one root action.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize, MaxSize)]
pub struct RootAction {
    /// Visits `N(root, a)`.
    pub visits: u32,
    /// Mean discounted return `Q(root, a)` (not normalised; 0 unvisited).
    pub q: f32,
    /// The prior `π(a)` the search used.
    pub prior: f32,
}

/// One step of the principal variation.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, MaxSize)]
pub struct PredictedStep {
    /// The action taken.
    pub action: Action,
    /// The ego's pose after it, as the world model predicts.
    pub pose: Pose,
    /// Whether the step follows the tree's most-visited path (`false`: the
    /// tree ended and the prediction continues with `IDLE`).
    pub in_tree: bool,
}

/// What a search found.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, MaxSize)]
pub struct SearchReport {
    /// The action with most root visits (ties: higher `Q`, then lower index).
    pub choice: Action,
    /// Per root action, in SPEC §1 index order.
    pub root: [RootAction; Action::COUNT],
    /// Simulations run.
    pub simulations: u32,
    /// Expansions refused because the arena was full.
    pub refused_expansions: u32,
    /// Nodes in the tree at the end.
    pub nodes: u32,
    /// The principal variation with predicted ego poses.
    pub predicted: heapless::Vec<PredictedStep, PREDICTED_STEPS>,
}

/// Sentinel of a missing child.
const NO_CHILD: u32 = u32::MAX;

#[derive(Clone, Copy, Debug, PartialEq)]
struct Node {
    children: [u32; Action::COUNT],
    visits: [u32; Action::COUNT],
    return_sum: ActionValues,
}

impl Node {
    const EMPTY: Node = Node {
        children: [NO_CHILD; Action::COUNT],
        visits: [0; Action::COUNT],
        return_sum: [0.0; Action::COUNT],
    };

    fn stats(&self) -> NodeStats {
        let mut q = [0.0f32; Action::COUNT];
        for ((q, w), n) in q.iter_mut().zip(&self.return_sum).zip(&self.visits) {
            if *n > 0 {
                *q = w / *n as f32;
            }
        }
        NodeStats { q, n: self.visits }
    }

    fn child(&self, action: Action) -> Option<u32> {
        self.children
            .get(action.index())
            .copied()
            .filter(|&c| c != NO_CHILD)
    }
}

/// One entry of a simulation's path: where it was, what it did, what it got.
#[derive(Clone, Copy)]
struct PathStep {
    node: u32,
    action: Action,
    reward: f32,
}

/// PUCT's per-action weights of one search, computed once from its
/// [`Guidance`] and the profile's score (SPEC §8).
struct PuctWeights {
    exploration: ActionValues,
    ties: ActionValues,
}

impl PuctWeights {
    fn new(config: &SearchConfig, guidance: &Guidance, offered: ActionSet) -> Self {
        let exploration =
            select::exploration_weights(config.score, &guidance.prior, guidance.trust, offered);
        PuctWeights {
            exploration,
            ties: select::tie_weights(config.score, &guidance.prior, &exploration),
        }
    }
}

/// The actions a node offers: at the root what the guidance allows of the
/// model's (the shield's veto, SPEC §11), below it all the model's.
#[derive(Clone, Copy)]
struct Offered {
    root: ActionSet,
    below: ActionSet,
}

impl Offered {
    fn new(model: ActionSet, guidance: &Guidance) -> Self {
        let root = guidance.root.and(model);
        Offered {
            root: if root.is_empty() {
                guidance.root.or_all()
            } else {
                root
            },
            below: model,
        }
    }

    fn at(self, node: u32) -> ActionSet {
        if node == 0 { self.root } else { self.below }
    }
}

/// How one search picks actions inside the tree.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Guidance {
    /// The rule.
    pub rule: SelectionRule,
    /// `π`, per action (used by PUCT at every node: the LLM was asked about
    /// the root's scene, and its prior is the only one there is).
    pub prior: ActionValues,
    /// `C_t`: how far PUCT follows `prior` (SPEC §8's blend, or the scale
    /// of paper Eq. 7's bonus).
    pub trust: f32,
    /// The actions the root may take, of those the model offers
    /// ([`ActionSet::ALL`]: every one): the shield's (SPEC §11). Deeper
    /// nodes take every action the model offers. Where none of these is
    /// offered, the root takes these all the same (`SLOWER`, when the
    /// shield vetoed everything).
    pub root: ActionSet,
}

/// The search tree in a fixed arena of `NODES` nodes (about 60 bytes each).
#[derive(Clone, Debug)]
pub struct Tree<const NODES: usize = DEFAULT_NODES> {
    nodes: heapless::Vec<Node, NODES>,
}

impl<const NODES: usize> Default for Tree<NODES> {
    fn default() -> Self {
        Tree {
            nodes: heapless::Vec::new(),
        }
    }
}

impl<const NODES: usize> Tree<NODES> {
    /// An empty arena.
    #[must_use]
    pub fn new() -> Self {
        Self::default()
    }

    /// Runs `config.simulations` simulations from `root` and reports the
    /// choice (SPEC §8). The arena is cleared first. The simulations fork
    /// `root` into one copy on the stack; [`Tree::search_in`] takes that
    /// copy from the caller instead.
    pub fn search<M: WorldModel, R: Rng + ?Sized>(
        &mut self,
        root: &M,
        guidance: &Guidance,
        config: &SearchConfig,
        rng: &mut R,
    ) -> Result<SearchReport, SearchError> {
        let mut scratch = root.clone();
        self.search_in(root, &mut scratch, guidance, config, rng)
    }

    /// [`Tree::search`] forking `root` into `scratch` (any model of the
    /// same kind: it is overwritten with [`Clone::clone_from`]) for every
    /// simulation, so that no world is copied onto the stack: the planner
    /// keeps `scratch` in its own memory (issue 14's stack bound).
    pub fn search_in<M: WorldModel, R: Rng + ?Sized>(
        &mut self,
        root: &M,
        scratch: &mut M,
        guidance: &Guidance,
        config: &SearchConfig,
        rng: &mut R,
    ) -> Result<SearchReport, SearchError> {
        let depth = usize::try_from(config.depth).unwrap_or(usize::MAX);
        if depth == 0 || depth > MAX_DEPTH {
            return Err(SearchError::BadDepth);
        }
        if config.simulations == 0 {
            return Err(SearchError::NoSimulations);
        }
        if config.rollout == (Rollout::Coarse { frames: 0 }) {
            return Err(SearchError::BadRollout);
        }
        let parameters = [
            guidance.trust,
            config.gamma,
            config.tau,
            config.lambda,
            config.c_uct,
        ];
        if !parameters
            .iter()
            .chain(guidance.prior.iter())
            .all(|v| v.is_finite())
        {
            return Err(SearchError::NonFinite);
        }
        self.nodes.clear();
        self.nodes
            .push(Node::EMPTY)
            .map_err(|_| SearchError::NoCapacity)?;

        let q_scale = config.q_scale();
        let allowed = root.actions();
        let offered = Offered::new(allowed, guidance);
        // SPEC §8's uniform part spreads over what a node offers.
        let puct = PuctWeights::new(config, guidance, offered.below);
        let root_puct = PuctWeights::new(config, guidance, offered.root);
        let mut refused = 0u32;
        let mut path = [PathStep {
            node: 0,
            action: Action::Idle,
            reward: 0.0,
        }; MAX_DEPTH];
        for _ in 0..config.simulations {
            let model = &mut *scratch;
            model.clone_from(root);
            let mut node = 0u32;
            let mut steps = 0usize;
            let mut discount = 1.0f32;
            let mut leaf_value = 0.0f32;
            while steps < depth && discount >= config.tau {
                let weights = if node == 0 { &root_puct } else { &puct };
                let here = offered.at(node);
                let action = self.select(node, guidance.rule, weights, config, q_scale, here);
                let transition = model.step(action);
                let reward = sanitise(transition.reward);
                if let Some(slot) = path.get_mut(steps) {
                    *slot = PathStep {
                        node,
                        action,
                        reward,
                    };
                }
                steps += 1;
                discount *= config.gamma;
                if transition.terminal {
                    break;
                }
                if let Some(child) = self.nodes.get(node as usize).and_then(|n| n.child(action)) {
                    node = child;
                    continue;
                }
                if !self.expand(node, action) {
                    refused = refused.saturating_add(1);
                }
                leaf_value = rollout(model, steps, depth, discount, config, allowed, rng);
                break;
            }
            self.backpropagate(path.get(..steps).unwrap_or(&[]), leaf_value, config.gamma);
        }
        Ok(self.report(
            root,
            scratch,
            guidance,
            config.simulations,
            refused,
            offered,
        ))
    }

    fn select(
        &self,
        node: u32,
        rule: SelectionRule,
        puct: &PuctWeights,
        config: &SearchConfig,
        q_scale: f32,
        allowed: ActionSet,
    ) -> Action {
        let mut stats = self
            .nodes
            .get(node as usize)
            .map(Node::stats)
            .unwrap_or_default();
        match rule {
            SelectionRule::TrustPuct => {
                if node == 0
                    && config.first_play == FirstPlay::EachAtRoot
                    && let Some(untried) = first_untried(&stats, &puct.ties, allowed)
                {
                    return untried;
                }
                let optimistic = match config.first_play {
                    FirstPlay::Zero | FirstPlay::EachAtRoot => false,
                    FirstPlay::OptimisticAtRoot => node == 0,
                    FirstPlay::Optimistic => true,
                };
                if optimistic && stats.n.iter().any(|&n| n > 0) {
                    for (q, n) in stats.q.iter_mut().zip(&stats.n) {
                        if *n == 0 {
                            *q = q_scale;
                        }
                    }
                }
                let scores = select::puct_scores(&stats, &puct.exploration, config.lambda, q_scale);
                select::puct_choice_among(&scores, &puct.ties, allowed)
            }
            SelectionRule::Ucb1 => {
                select::ucb1_choice_among(&stats, config.c_uct, q_scale, allowed)
            }
        }
    }

    /// Adds the child `(node, action)`; `false` when the arena is full.
    fn expand(&mut self, node: u32, action: Action) -> bool {
        let Ok(index) = u32::try_from(self.nodes.len()) else {
            return false;
        };
        if index == NO_CHILD || self.nodes.push(Node::EMPTY).is_err() {
            return false;
        }
        if let Some(slot) = self
            .nodes
            .get_mut(node as usize)
            .and_then(|n| n.children.get_mut(action.index()))
        {
            *slot = index;
        }
        true
    }

    fn backpropagate(&mut self, path: &[PathStep], leaf_value: f32, gamma: f32) {
        let mut value = leaf_value;
        for step in path.iter().rev() {
            value = step.reward + gamma * value;
            if let Some(node) = self.nodes.get_mut(step.node as usize) {
                let a = step.action.index();
                if let (Some(n), Some(w)) = (node.visits.get_mut(a), node.return_sum.get_mut(a)) {
                    *n = n.saturating_add(1);
                    *w += value;
                }
            }
        }
    }

    fn report<M: WorldModel>(
        &self,
        root: &M,
        scratch: &mut M,
        guidance: &Guidance,
        simulations: u32,
        refused: u32,
        offered: Offered,
    ) -> SearchReport {
        let root_node = self.nodes.first().copied().unwrap_or(Node::EMPTY);
        let stats = root_node.stats();
        let mut root_actions = [RootAction::default(); Action::COUNT];
        for (i, r) in root_actions.iter_mut().enumerate() {
            *r = RootAction {
                visits: stats.n.get(i).copied().unwrap_or(0),
                q: stats.q.get(i).copied().unwrap_or(0.0),
                prior: guidance.prior.get(i).copied().unwrap_or(0.0),
            };
        }
        SearchReport {
            choice: most_visited(&stats, offered.root),
            root: root_actions,
            simulations,
            refused_expansions: refused,
            nodes: u32::try_from(self.nodes.len()).unwrap_or(u32::MAX),
            predicted: self.principal_variation(root, scratch, offered),
        }
    }

    /// Follows the most-visited path from the root for up to
    /// [`PREDICTED_STEPS`] steps, continuing with `IDLE` past the tree
    /// (stepping `root` forked into `model`).
    fn principal_variation<M: WorldModel>(
        &self,
        root: &M,
        model: &mut M,
        offered: Offered,
    ) -> heapless::Vec<PredictedStep, PREDICTED_STEPS> {
        let mut predicted = heapless::Vec::new();
        model.clone_from(root);
        let mut node = Some(0u32);
        for _ in 0..PREDICTED_STEPS {
            let set = offered.at(node.unwrap_or(u32::MAX));
            let here = node
                .and_then(|i| self.nodes.get(i as usize))
                .filter(|n| n.visits.iter().any(|&v| v > 0));
            let (action, in_tree) = match here {
                Some(n) => (most_visited(&n.stats(), set), true),
                None => (Action::Idle, false),
            };
            node = here.and_then(|n| n.child(action));
            let transition = model.step(action);
            let step = PredictedStep {
                action,
                pose: model.ego_pose(),
                in_tree,
            };
            if predicted.push(step).is_err() || transition.terminal {
                break;
            }
        }
        predicted
    }
}

/// The untried action of `allowed` with the largest `weights`, ties to the
/// lower index; `None` once every one has a visit.
fn first_untried(stats: &NodeStats, weights: &ActionValues, allowed: ActionSet) -> Option<Action> {
    let mut best: Option<(Action, f32)> = None;
    for a in allowed.or_all().iter() {
        if stats.n.get(a.index()).copied().unwrap_or(0) > 0 {
            continue;
        }
        let w = weights.get(a.index()).copied().unwrap_or(0.0);
        if best.is_none_or(|(_, bw)| w > bw) {
            best = Some((a, w));
        }
    }
    best.map(|(a, _)| a)
}

/// Most visits, then higher `Q`, then lower index (SPEC §8), among the
/// actions of `allowed`.
fn most_visited(stats: &NodeStats, allowed: ActionSet) -> Action {
    let mut actions = allowed.iter().map(Action::index);
    let mut best = actions.next().unwrap_or(Action::Idle.index());
    for i in actions {
        let (n, q) = (
            stats.n.get(i).copied().unwrap_or(0),
            stats.q.get(i).copied().unwrap_or(0.0),
        );
        let (bn, bq) = (
            stats.n.get(best).copied().unwrap_or(0),
            stats.q.get(best).copied().unwrap_or(0.0),
        );
        if n > bn || (n == bn && q > bq) {
            best = i;
        }
    }
    Action::from_index(best).unwrap_or(Action::Idle)
}

fn sanitise(reward: f32) -> f32 {
    if reward.is_finite() {
        math::clamp01(reward)
    } else {
        0.0
    }
}

/// Uniform random actions of `allowed` from `steps` to the cut-off, each
/// stepped as `config.rollout` says; the return is discounted from the
/// leaf (its first reward counts in full).
fn rollout<M: WorldModel, R: Rng + ?Sized>(
    model: &mut M,
    mut steps: usize,
    depth: usize,
    mut discount: f32,
    config: &SearchConfig,
    allowed: ActionSet,
    rng: &mut R,
) -> f32 {
    let mut value = 0.0f32;
    let mut weight = 1.0f32;
    while steps < depth && discount >= config.tau {
        let action = uniform_action(rng, allowed);
        let transition = model.rollout_step(action, config.rollout);
        value += weight * sanitise(transition.reward);
        if transition.terminal {
            break;
        }
        weight *= config.gamma;
        discount *= config.gamma;
        steps += 1;
    }
    value
}

/// A uniform action of `allowed` (all when it is empty), without modulo
/// bias (Lemire's multiply-shift); one draw from `rng` either way.
fn uniform_action<R: Rng + ?Sized>(rng: &mut R, allowed: ActionSet) -> Action {
    let allowed = allowed.or_all();
    let index = (u64::from(rng.next_u32()) * allowed.len() as u64) >> 32;
    allowed
        .nth(usize::try_from(index).unwrap_or(0))
        .unwrap_or(Action::Idle)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::Pcg32;
    use rand_core::SeedableRng;

    /// A lane on a line: FASTER earns 1, SLOWER 0.2, the rest 0.5; with a
    /// wall, LANE_LEFT from lane 0 is a crash.
    #[derive(Clone, Copy)]
    struct Line {
        x: f32,
        lane: i32,
        wall: bool,
    }

    impl WorldModel for Line {
        fn step(&mut self, action: Action) -> Transition {
            match action {
                Action::Faster => {
                    self.x += 2.0;
                    Transition {
                        reward: 1.0,
                        terminal: false,
                    }
                }
                Action::Slower => {
                    self.x += 0.5;
                    Transition {
                        reward: 0.2,
                        terminal: false,
                    }
                }
                Action::LaneLeft if self.wall && self.lane == 0 => Transition {
                    reward: 0.0,
                    terminal: true,
                },
                Action::LaneLeft => {
                    self.lane -= 1;
                    Transition {
                        reward: 0.5,
                        terminal: false,
                    }
                }
                Action::LaneRight => {
                    self.lane += 1;
                    Transition {
                        reward: 0.5,
                        terminal: false,
                    }
                }
                Action::Idle => {
                    self.x += 1.0;
                    Transition {
                        reward: 0.5,
                        terminal: false,
                    }
                }
            }
        }

        fn ego_pose(&self) -> Pose {
            Pose {
                x: self.x,
                y: 4.0 * self.lane as f32,
                heading: 0.0,
            }
        }
    }

    /// Lane changes stepped by any [`NoLaneChanges`] (selection or rollout).
    static LATERAL_STEPS: core::sync::atomic::AtomicU32 = core::sync::atomic::AtomicU32::new(0);

    /// [`Line`] where lane changes pay best but are not offered; every one
    /// stepped is counted in [`LATERAL_STEPS`].
    #[derive(Clone, Copy)]
    struct NoLaneChanges {
        line: Line,
        lateral: bool,
    }

    impl WorldModel for NoLaneChanges {
        fn step(&mut self, action: Action) -> Transition {
            if matches!(action, Action::LaneLeft | Action::LaneRight) {
                LATERAL_STEPS.fetch_add(1, core::sync::atomic::Ordering::Relaxed);
                self.lateral = true;
                return Transition {
                    reward: 1.0,
                    terminal: false,
                };
            }
            let t = self.line.step(action);
            Transition {
                reward: if self.lateral { 0.0 } else { t.reward },
                terminal: t.terminal || self.lateral,
            }
        }

        fn ego_pose(&self) -> Pose {
            self.line.ego_pose()
        }

        fn actions(&self) -> ActionSet {
            ActionSet::LONGITUDINAL
        }
    }

    #[test]
    fn the_search_tries_no_action_the_model_does_not_offer() {
        let root = NoLaneChanges {
            line: Line {
                x: 0.0,
                lane: 1,
                wall: false,
            },
            lateral: false,
        };
        let config = SearchConfig {
            simulations: 200,
            ..SearchConfig::default()
        };
        // A prior that would send PUCT lane-changing, and UCB1's
        // untried-first, which starts at LANE_LEFT.
        for rule in [SelectionRule::TrustPuct, SelectionRule::Ucb1] {
            let mut tree: Tree<256> = Tree::new();
            let mut rng = Pcg32::seed_from_u64(3);
            let g = guidance(rule, [0.45, 0.05, 0.4, 0.05, 0.05]);
            let report = tree.search(&root, &g, &config, &mut rng).unwrap();
            assert_eq!(report.choice, Action::Faster, "{rule:?}");
            assert_eq!(report.root[0].visits + report.root[2].visits, 0, "{rule:?}");
            assert_eq!(
                report.root.iter().map(|r| r.visits).sum::<u32>(),
                200,
                "{rule:?}"
            );
            assert!(
                report
                    .predicted
                    .iter()
                    .all(|p| !matches!(p.action, Action::LaneLeft | Action::LaneRight))
            );
        }
        // Neither selection nor the random rollouts stepped a lane change.
        assert_eq!(LATERAL_STEPS.load(core::sync::atomic::Ordering::Relaxed), 0);
    }

    /// Steps of any [`Rolled`]: exact ones, and coarse rollout ones.
    static EXACT_STEPS: core::sync::atomic::AtomicU32 = core::sync::atomic::AtomicU32::new(0);
    static COARSE_STEPS: core::sync::atomic::AtomicU32 = core::sync::atomic::AtomicU32::new(0);

    /// [`Line`] counting its steps: [`WorldModel::step`] in
    /// [`EXACT_STEPS`], a coarse [`WorldModel::rollout_step`] of 3 frames
    /// in [`COARSE_STEPS`] (both step the line alike).
    #[derive(Clone, Copy)]
    struct Rolled(Line);

    impl WorldModel for Rolled {
        fn step(&mut self, action: Action) -> Transition {
            EXACT_STEPS.fetch_add(1, core::sync::atomic::Ordering::Relaxed);
            self.0.step(action)
        }

        fn rollout_step(&mut self, action: Action, rollout: Rollout) -> Transition {
            if rollout == (Rollout::Coarse { frames: 3 }) {
                COARSE_STEPS.fetch_add(1, core::sync::atomic::Ordering::Relaxed);
                self.0.step(action)
            } else {
                self.step(action)
            }
        }

        fn ego_pose(&self) -> Pose {
            self.0.ego_pose()
        }
    }

    #[test]
    fn a_coarse_rollout_steps_only_the_rollouts_coarse() {
        use core::sync::atomic::Ordering::Relaxed;
        let root = Rolled(Line {
            x: 0.0,
            lane: 1,
            wall: false,
        });
        let (simulations, depth) = (40u32, 10u32);
        let exact = SearchConfig {
            simulations,
            depth,
            // Every simulation runs to the cut-off.
            tau: 0.0,
            ..SearchConfig::default()
        };
        let coarse = SearchConfig {
            rollout: Rollout::Coarse { frames: 3 },
            ..exact
        };
        let g = guidance(SelectionRule::TrustPuct, [0.2; 5]);
        let mut tree: Tree = Tree::new();
        let a = tree.search(&root, &g, &exact, &mut Pcg32::seed_from_u64(5));
        assert_eq!(
            COARSE_STEPS.load(Relaxed),
            0,
            "an exact search steps nothing coarse"
        );
        // Every step of every simulation, and the report's prediction.
        let predicted = PREDICTED_STEPS as u32;
        let tree_steps_before = EXACT_STEPS.load(Relaxed);
        assert_eq!(tree_steps_before, simulations * depth + predicted);
        let b = tree.search(&root, &g, &coarse, &mut Pcg32::seed_from_u64(5));
        // Here a coarse step is the exact one: the same search.
        assert_eq!(a, b);
        let (tree_steps, rollout_steps) = (
            EXACT_STEPS.load(Relaxed) - tree_steps_before - predicted,
            COARSE_STEPS.load(Relaxed),
        );
        assert_eq!(tree_steps + rollout_steps, simulations * depth);
        // Each simulation steps its tree path exactly (at least one step),
        // and the tree is shallower than the cut-off.
        assert!(tree_steps >= simulations, "{tree_steps}");
        assert!(
            rollout_steps > tree_steps,
            "{rollout_steps} vs {tree_steps}"
        );
        let none = SearchConfig {
            rollout: Rollout::Coarse { frames: 0 },
            ..exact
        };
        assert_eq!(
            tree.search(&root, &g, &none, &mut Pcg32::seed_from_u64(5)),
            Err(SearchError::BadRollout)
        );
    }

    fn guidance(rule: SelectionRule, prior: ActionValues) -> Guidance {
        Guidance {
            rule,
            prior,
            trust: 1.0,
            root: ActionSet::ALL,
        }
    }

    #[test]
    fn the_search_finds_the_best_action_under_both_rules() {
        let config = SearchConfig {
            simulations: 200,
            ..SearchConfig::default()
        };
        for rule in [SelectionRule::TrustPuct, SelectionRule::Ucb1] {
            let mut tree: Tree = Tree::new();
            let report = tree
                .search(
                    &Line {
                        x: 0.0,
                        lane: 0,
                        wall: false,
                    },
                    &guidance(rule, [0.2; 5]),
                    &config,
                    &mut Pcg32::seed_from_u64(1),
                )
                .unwrap();
            assert_eq!(report.choice, Action::Faster, "{rule:?}: {report:?}");
            assert_eq!(report.root.iter().map(|r| r.visits).sum::<u32>(), 200);
            assert_eq!(report.refused_expansions, 0);
            assert!(
                report
                    .predicted
                    .first()
                    .is_some_and(|p| p.action == Action::Faster && p.pose.x == 2.0)
            );
        }
    }

    #[test]
    fn a_restricted_root_limits_only_the_root() {
        let config = SearchConfig {
            simulations: 100,
            ..SearchConfig::default()
        };
        // LANE_LEFT into the wall is a crash: SLOWER is the better of the two.
        let model = Line {
            x: 0.0,
            lane: 0,
            wall: true,
        };
        let root = ActionSet::of(&[Action::LaneLeft, Action::Slower]);
        for rule in [SelectionRule::TrustPuct, SelectionRule::Ucb1] {
            let g = Guidance {
                root,
                ..guidance(rule, [0.1, 0.1, 0.1, 0.6, 0.1])
            };
            let report = Tree::<256>::new()
                .search(&model, &g, &config, &mut Pcg32::seed_from_u64(6))
                .unwrap();
            assert_eq!(report.choice, Action::Slower, "{rule:?}");
            let visits = report.root.map(|r| r.visits);
            assert_eq!(visits[0] + visits[4], 100, "{rule:?}: {visits:?}");
            // Below the root the other actions are back (the best, FASTER,
            // where the prior points to it).
            let second = report.predicted.get(1).map(|p| p.action);
            assert!(
                second.is_some_and(|a| !root.contains(a)),
                "{rule:?}: {second:?}"
            );
            if rule == SelectionRule::TrustPuct {
                assert_eq!(second, Some(Action::Faster));
            }
        }
    }

    #[test]
    fn a_crash_is_worth_nothing() {
        let config = SearchConfig {
            simulations: 100,
            ..SearchConfig::default()
        };
        let mut tree: Tree = Tree::new();
        let model = Line {
            x: 0.0,
            lane: 0,
            wall: true,
        };
        let report = tree
            .search(
                &model,
                &guidance(SelectionRule::Ucb1, [0.2; 5]),
                &config,
                &mut Pcg32::seed_from_u64(2),
            )
            .unwrap();
        let left = report.root[Action::LaneLeft.index()];
        assert_eq!(left.q, 0.0);
        assert!(left.visits < report.root[Action::Faster.index()].visits);
    }

    #[test]
    fn a_confident_prior_concentrates_the_visits() {
        let config = SearchConfig {
            simulations: 50,
            ..SearchConfig::default()
        };
        let mut tree: Tree = Tree::new();
        let model = Line {
            x: 0.0,
            lane: 1,
            wall: false,
        };
        let mut rng = Pcg32::seed_from_u64(3);
        let flat = tree
            .search(
                &model,
                &guidance(SelectionRule::TrustPuct, [0.2; 5]),
                &config,
                &mut rng,
            )
            .unwrap();
        let sharp = tree
            .search(
                &model,
                &guidance(SelectionRule::TrustPuct, [0.02, 0.02, 0.02, 0.92, 0.02]),
                &config,
                &mut rng,
            )
            .unwrap();
        let faster = |r: &SearchReport| r.root[Action::Faster.index()].visits;
        assert!(
            faster(&sharp) > faster(&flat),
            "{} vs {}",
            faster(&sharp),
            faster(&flat)
        );
    }

    #[test]
    fn an_optimistic_first_play_tries_every_root_action() {
        // A confident prior on a poor action (SLOWER earns 0.2 a step).
        let prior = [0.01, 0.01, 0.01, 0.01, 0.96];
        let model = Line {
            x: 0.0,
            lane: 1,
            wall: false,
        };
        let visits = |first_play| {
            let config = SearchConfig {
                first_play,
                ..SearchConfig::default()
            };
            let report = Tree::<256>::new()
                .search(
                    &model,
                    &guidance(SelectionRule::TrustPuct, prior),
                    &config,
                    &mut Pcg32::seed_from_u64(4),
                )
                .unwrap();
            report.root.map(|r| r.visits)
        };
        assert!(visits(FirstPlay::OptimisticAtRoot).iter().all(|&n| n >= 1));
        assert!(visits(FirstPlay::Zero).contains(&0));
        assert!(visits(FirstPlay::EachAtRoot).iter().all(|&n| n >= 1));
    }

    /// Every action pays 0.9 a step, as on an open highway.
    #[derive(Clone, Copy)]
    struct Plateau;

    impl WorldModel for Plateau {
        fn step(&mut self, _: Action) -> Transition {
            Transition {
                reward: 0.9,
                terminal: false,
            }
        }

        fn ego_pose(&self) -> Pose {
            Pose::default()
        }
    }

    #[test]
    fn a_confident_prior_can_keep_optimistic_first_play_from_the_other_actions() {
        // Issue 11's probe: π = 0.9 on one action at C_t = 1, 20
        // simulations, where every action pays well. The optimistic first
        // play values an untried root action at Qn = 1, which the tried
        // action's Qn = 0.9 plus its prior's bonus outweighs; only
        // EachAtRoot tries every action once.
        let prior = [0.025, 0.9, 0.025, 0.025, 0.025];
        let visits = |first_play| {
            let config = SearchConfig {
                first_play,
                simulations: 20,
                ..SearchConfig::default()
            };
            let report = Tree::<256>::new()
                .search(
                    &Plateau,
                    &guidance(SelectionRule::TrustPuct, prior),
                    &config,
                    &mut Pcg32::seed_from_u64(4),
                )
                .unwrap();
            report.root.map(|r| r.visits)
        };
        let optimistic = visits(FirstPlay::OptimisticAtRoot);
        assert!(optimistic.contains(&0), "{optimistic:?}");
        let each = visits(FirstPlay::EachAtRoot);
        assert!(each.iter().all(|&n| n >= 1), "{each:?}");
        assert!(each[Action::Idle.index()] >= 10, "{each:?}");
    }

    #[test]
    fn a_full_arena_keeps_searching_and_counts_refusals() {
        let config = SearchConfig {
            simulations: 40,
            ..SearchConfig::default()
        };
        let mut tree: Tree<4> = Tree::new();
        let report = tree
            .search(
                &Line {
                    x: 0.0,
                    lane: 1,
                    wall: false,
                },
                &guidance(SelectionRule::Ucb1, [0.2; 5]),
                &config,
                &mut Pcg32::seed_from_u64(5),
            )
            .unwrap();
        assert_eq!(report.nodes, 4);
        assert_eq!(report.root.iter().map(|r| r.visits).sum::<u32>(), 40);
        assert!(
            report.refused_expansions >= 30,
            "{}",
            report.refused_expansions
        );
    }

    #[test]
    fn the_same_seed_gives_the_same_report() {
        let config = SearchConfig::default();
        let g = guidance(SelectionRule::TrustPuct, [0.1, 0.3, 0.1, 0.4, 0.1]);
        let model = Line {
            x: 0.0,
            lane: 1,
            wall: false,
        };
        let a = Tree::<256>::new()
            .search(&model, &g, &config, &mut Pcg32::seed_from_u64(11))
            .unwrap();
        let b = Tree::<256>::new()
            .search(&model, &g, &config, &mut Pcg32::seed_from_u64(11))
            .unwrap();
        assert_eq!(a, b);
    }

    #[test]
    fn bad_configurations_are_errors() {
        let mut tree: Tree = Tree::new();
        let model = Line {
            x: 0.0,
            lane: 1,
            wall: false,
        };
        let g = guidance(SelectionRule::TrustPuct, [0.2; 5]);
        let mut rng = Pcg32::seed_from_u64(1);
        let deep = SearchConfig {
            depth: 33,
            ..SearchConfig::default()
        };
        assert_eq!(
            tree.search(&model, &g, &deep, &mut rng).err(),
            Some(SearchError::BadDepth)
        );
        let none = SearchConfig {
            simulations: 0,
            ..SearchConfig::default()
        };
        assert_eq!(
            tree.search(&model, &g, &none, &mut rng).err(),
            Some(SearchError::NoSimulations)
        );
        let nan = Guidance {
            trust: f32::NAN,
            ..g
        };
        assert_eq!(
            tree.search(&model, &nan, &SearchConfig::default(), &mut rng)
                .err(),
            Some(SearchError::NonFinite)
        );
        let mut empty: Tree<0> = Tree::new();
        assert_eq!(
            empty
                .search(&model, &g, &SearchConfig::default(), &mut rng)
                .err(),
            Some(SearchError::NoCapacity)
        );
    }
}
