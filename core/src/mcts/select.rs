//! Selection rules of the search (SPEC §8): trust-aware PUCT (the `ctrail`
//! profile's blend of the prior toward uniform, or paper Eq. 7) and UCB1,
//! the degraded fallback and the "without Dirichlet policy" ablation.

use crate::config::Profile;
use crate::policy::ActionValues;
use crate::{Action, ActionSet, math};
use postcard::experimental::max_size::MaxSize;
use serde::{Deserialize, Serialize};

/// Search hyper-parameters with SPEC's defaults (SPEC §8); [`Default`] is
/// the `ctrail` profile's.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct SearchConfig {
    /// Which PUCT score: `TrustBlend` in `ctrail`, `Paper` in `paper`.
    pub score: ScoreRule,
    /// Simulations per plan `K`, 50.
    pub simulations: u32,
    /// Cut-off depth in policy steps, 10.
    pub depth: u32,
    /// Discount `gamma`, 0.99.
    pub gamma: f32,
    /// A simulation stops once `gamma^d < tau`, 0.01.
    pub tau: f32,
    /// Prior weight `lambda` of PUCT, 1.0.
    pub lambda: f32,
    /// Exploration constant of UCB1, `sqrt 2`.
    pub c_uct: f32,
    /// Below this `C_t` the planner falls back to UCB1, 0.05.
    pub trust_floor: f32,
    /// The value PUCT gives an action not yet tried at a visited node.
    pub first_play: FirstPlay,
    /// How the random rollouts step the world model: `Exact` in both
    /// profiles (issue 14's cheaper rollout is opt-in).
    pub rollout: Rollout,
}

/// How the search's random rollouts (SPEC §8, paper Algorithm 1's
/// `Rollout`) step the world model. The tree's own steps — selection and
/// the expanded leaf's — are always exact; only the uniform random actions
/// from the leaf to the cut-off may be stepped coarser (issue 14).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, Serialize, Deserialize, MaxSize)]
pub enum Rollout {
    /// Every rollout step is the world model's exact policy step.
    #[default]
    Exact,
    /// A rollout step integrates the same policy step (the same time) in
    /// `frames` frames instead of the model's own count (for the
    /// simulator: `frames` frames of `1 / (frames · policy_frequency)` s,
    /// in place of 15 of 1/15 s); 0 is refused ([`super::SearchError`]),
    /// a count at or above the model's own is the exact step.
    Coarse {
        /// Frames per rollout step, at least 1.
        frames: u16,
    },
}

/// PUCT's exploration term (SPEC §8).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, Serialize, Deserialize, MaxSize)]
pub enum ScoreRule {
    /// `lambda P(a) sqrt(N) / (1 + N(a))` with `P = C_t π + (1 - C_t) u`:
    /// the LLM's prior at full trust, uniform over the offered actions at
    /// none (profile `ctrail`).
    #[default]
    TrustBlend,
    /// `lambda C_t π(a) sqrt(N) / (1 + N(a))`, paper Eq. 7 (profile `paper`).
    Paper,
}

/// What PUCT takes `Q(h, a)` to be for an action not yet tried at a node
/// that has been visited (SPEC §8 leaves it open; at a fresh node every
/// action ties and the prior picks, whatever this says).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, Serialize, Deserialize, MaxSize)]
pub enum FirstPlay {
    /// 0, the value of a crash: a confident prior is never questioned.
    Zero,
    /// The best value (`Qn = 1`) at the root, 0 deeper: every root action is
    /// tried once, in prior order, before any is tried twice.
    #[default]
    OptimisticAtRoot,
    /// The best value at every node.
    Optimistic,
    /// At the root every offered action is tried once, in the order of the
    /// PUCT weights (`P`, then the lower index), before any is tried twice;
    /// deeper an untried action is valued 0.
    EachAtRoot,
}

impl SearchConfig {
    /// SPEC §8's defaults of `profile`.
    #[must_use]
    pub const fn for_profile(profile: Profile) -> Self {
        SearchConfig {
            score: match profile {
                Profile::Ctrail => ScoreRule::TrustBlend,
                Profile::Paper => ScoreRule::Paper,
            },
            simulations: 50,
            depth: 10,
            gamma: 0.99,
            tau: 0.01,
            lambda: 1.0,
            c_uct: core::f32::consts::SQRT_2,
            trust_floor: 0.05,
            first_play: FirstPlay::OptimisticAtRoot,
            rollout: Rollout::Exact,
        }
    }
}

impl Default for SearchConfig {
    fn default() -> Self {
        Self::for_profile(Profile::Ctrail)
    }
}

impl SearchConfig {
    /// `q_scale = Σ_{k<depth} gamma^k`, the largest discounted return of
    /// `[0, 1]` step rewards, so `Q / q_scale` lies in `[0, 1]` (SPEC §8).
    #[must_use]
    pub fn q_scale(&self) -> f32 {
        q_scale(self.gamma, self.depth)
    }
}

/// `Σ_{k<depth} gamma^k` (SPEC §8); 1 for depth 0 so division stays safe.
#[must_use]
pub fn q_scale(gamma: f32, depth: u32) -> f32 {
    let mut sum = 0.0f32;
    let mut term = 1.0f32;
    for _ in 0..depth {
        sum += term;
        term *= gamma;
    }
    if sum > 0.0 { sum } else { 1.0 }
}

/// Which rule picks the action to descend at a node (SPEC §8).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, Serialize, Deserialize, MaxSize)]
pub enum SelectionRule {
    /// Trust-aware PUCT, paper Eq. 7 (the default).
    #[default]
    TrustPuct,
    /// UCB1: the fallback and the "without Dirichlet policy" ablation.
    Ucb1,
}

/// The statistics of one node's actions: mean return `q` (not normalised)
/// and visit count `n`, in SPEC §1 index order.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct NodeStats {
    /// Mean discounted return `Q(h, a)`.
    pub q: ActionValues,
    /// Visits `N(h, a)`.
    pub n: [u32; Action::COUNT],
}

/// The weights PUCT's exploration term and its ties use (SPEC §8), per
/// action: `P(a) = C_t π(a) + (1 - C_t) u(a)` under
/// [`ScoreRule::TrustBlend`], with `u` uniform over `allowed` (all actions
/// when it is empty) and 0 elsewhere; `C_t π(a)` under [`ScoreRule::Paper`].
#[must_use]
pub fn exploration_weights(
    rule: ScoreRule,
    prior: &ActionValues,
    trust: f32,
    allowed: ActionSet,
) -> ActionValues {
    match rule {
        ScoreRule::TrustBlend => {
            let allowed = allowed.or_all();
            let uniform = 1.0 / allowed.len().max(1) as f32;
            let mut weights = [0.0f32; Action::COUNT];
            for ((i, w), p) in weights.iter_mut().enumerate().zip(prior) {
                let u = if Action::from_index(i).is_some_and(|a| allowed.contains(a)) {
                    uniform
                } else {
                    0.0
                };
                *w = trust * p + (1.0 - trust) * u;
            }
            weights
        }
        ScoreRule::Paper => prior.map(|p| trust * p),
    }
}

/// What PUCT's ties go to (SPEC §8): `P` under [`ScoreRule::TrustBlend`],
/// `π` under [`ScoreRule::Paper`].
#[must_use]
pub fn tie_weights(rule: ScoreRule, prior: &ActionValues, weights: &ActionValues) -> ActionValues {
    match rule {
        ScoreRule::TrustBlend => *weights,
        ScoreRule::Paper => *prior,
    }
}

/// PUCT scores `Q/q_scale + lambda w(a) sqrt(N(h)) / (1 + N(h,a))` with `w`
/// from [`exploration_weights`] (SPEC §8).
#[must_use]
pub fn puct_scores(
    stats: &NodeStats,
    weights: &ActionValues,
    lambda: f32,
    q_scale: f32,
) -> ActionValues {
    let total: u32 = stats.n.iter().sum();
    let root = math::sqrt(total as f32);
    let mut scores = [0.0f32; Action::COUNT];
    for (((s, q), n), w) in scores.iter_mut().zip(&stats.q).zip(&stats.n).zip(weights) {
        *s = q / q_scale + lambda * w * root / (1.0 + *n as f32);
    }
    scores
}

/// The PUCT choice: the highest score; ties to the larger `prior` (the
/// [`tie_weights`]), then the lower index (SPEC §8). NaN scores never win.
#[must_use]
pub fn puct_choice(scores: &ActionValues, prior: &ActionValues) -> Action {
    puct_choice_among(scores, prior, ActionSet::ALL)
}

/// [`puct_choice`] among the actions of `allowed` only (all of them when it
/// is empty).
#[must_use]
pub fn puct_choice_among(
    scores: &ActionValues,
    prior: &ActionValues,
    allowed: ActionSet,
) -> Action {
    let allowed = allowed.or_all();
    let mut actions = allowed.iter().map(Action::index);
    let mut best = actions.next().unwrap_or(0);
    for i in actions {
        let (s, p) = (
            scores.get(i).copied().unwrap_or(f32::NAN),
            prior.get(i).copied().unwrap_or(0.0),
        );
        let (bs, bp) = (
            scores.get(best).copied().unwrap_or(f32::NAN),
            prior.get(best).copied().unwrap_or(0.0),
        );
        if s > bs || (s == bs && p > bp) || (bs.is_nan() && !s.is_nan()) {
            best = i;
        }
    }
    Action::from_index(best).unwrap_or(Action::Idle)
}

/// The UCB1 choice `Qn + c sqrt(ln N(h) / N(h,a))`, each untried action
/// first in index order (SPEC §8); ties to the lower index.
#[must_use]
pub fn ucb1_choice(stats: &NodeStats, c_uct: f32, q_scale: f32) -> Action {
    ucb1_choice_among(stats, c_uct, q_scale, ActionSet::ALL)
}

/// [`ucb1_choice`] among the actions of `allowed` only (all of them when it
/// is empty); `N(h)` counts the visits of those actions.
#[must_use]
pub fn ucb1_choice_among(
    stats: &NodeStats,
    c_uct: f32,
    q_scale: f32,
    allowed: ActionSet,
) -> Action {
    let allowed = allowed.or_all();
    if let Some(a) = allowed
        .iter()
        .find(|a| stats.n.get(a.index()).copied().unwrap_or(0) == 0)
    {
        return a;
    }
    let total: u32 = allowed.iter().filter_map(|a| stats.n.get(a.index())).sum();
    let log_total = math::ln(total as f32);
    let mut best = (allowed.nth(0).unwrap_or(Action::Idle), f32::NEG_INFINITY);
    for a in allowed.iter() {
        let (Some(q), Some(n)) = (stats.q.get(a.index()), stats.n.get(a.index())) else {
            continue;
        };
        let s = q / q_scale + c_uct * math::sqrt(log_total / *n as f32);
        if s > best.1 {
            best = (a, s);
        }
    }
    best.0
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_fresh_node_follows_the_prior() {
        let stats = NodeStats::default();
        let prior = [0.1, 0.2, 0.1, 0.5, 0.1];
        let weights = exploration_weights(ScoreRule::TrustBlend, &prior, 1.0, ActionSet::ALL);
        let scores = puct_scores(&stats, &weights, 1.0, 9.56);
        assert_eq!(scores, [0.0; 5]);
        assert_eq!(puct_choice(&scores, &prior), Action::Faster);
        assert_eq!(puct_choice(&scores, &[0.2; 5]), Action::LaneLeft);
    }

    #[test]
    fn scores_follow_eq_7() {
        let stats = NodeStats {
            q: [1.0, 2.0, 0.0, 4.0, 0.5],
            n: [1, 2, 0, 4, 1],
        };
        let prior = [0.2; 5];
        let weights = exploration_weights(ScoreRule::Paper, &prior, 0.5, ActionSet::ALL);
        let s = puct_scores(&stats, &weights, 1.0, 2.0);
        let root = 8.0f32.sqrt();
        assert!((s[3] - (2.0 + 0.5 * 0.2 * root / 5.0)).abs() < 1e-6);
        assert!((s[2] - (0.5 * 0.2 * root)).abs() < 1e-6);
    }

    #[test]
    fn the_blend_goes_from_the_prior_at_full_trust_to_uniform_at_none() {
        let prior = [0.0, 0.9, 0.0, 0.05, 0.05];
        let blend = |trust| {
            exploration_weights(
                ScoreRule::TrustBlend,
                &prior,
                trust,
                ActionSet::LONGITUDINAL,
            )
        };
        assert_eq!(blend(1.0), prior);
        let third = 1.0 / 3.0;
        assert_eq!(blend(0.0), [0.0, third, 0.0, third, third]);
        let half = blend(0.5);
        assert!((half[1] - (0.45 + third / 2.0)).abs() < 1e-6, "{half:?}");
        assert!((half.iter().sum::<f32>() - 1.0).abs() < 1e-6);
        // Paper Eq. 7: lower trust shrinks every bonus alike.
        let paper = exploration_weights(ScoreRule::Paper, &prior, 0.5, ActionSet::ALL);
        assert_eq!(paper, prior.map(|p| 0.5 * p));
        assert_eq!(tie_weights(ScoreRule::Paper, &prior, &paper), prior);
        assert_eq!(tie_weights(ScoreRule::TrustBlend, &prior, &half), half);
    }

    #[test]
    fn ucb1_tries_everything_first() {
        let stats = NodeStats {
            q: [1.0; 5],
            n: [1, 1, 0, 1, 0],
        };
        assert_eq!(
            ucb1_choice(&stats, core::f32::consts::SQRT_2, 1.0),
            Action::LaneRight
        );
        let tried = NodeStats {
            q: [0.0, 0.0, 0.0, 5.0, 0.0],
            n: [3; 5],
        };
        assert_eq!(
            ucb1_choice(&tried, core::f32::consts::SQRT_2, 1.0),
            Action::Faster
        );
    }

    #[test]
    fn a_restricted_choice_never_leaves_its_set() {
        let l = ActionSet::LONGITUDINAL;
        // LANE_LEFT has the best score and the largest prior: not allowed.
        let scores = [9.0, 1.0, 8.0, 2.0, 0.5];
        let prior = [0.9, 0.02, 0.05, 0.02, 0.01];
        assert_eq!(puct_choice_among(&scores, &prior, l), Action::Faster);
        assert_eq!(puct_choice_among(&[0.0; 5], &prior, l), Action::Idle);
        // Untried first, among the allowed: LANE_LEFT and LANE_RIGHT are
        // untried but not offered.
        let stats = NodeStats {
            q: [0.0, 1.0, 0.0, 1.0, 1.0],
            n: [0, 1, 0, 0, 1],
        };
        assert_eq!(ucb1_choice_among(&stats, 1.4, 1.0, l), Action::Faster);
        let tried = NodeStats {
            q: [50.0, 0.0, 50.0, 0.0, 3.0],
            n: [1, 3, 1, 3, 3],
        };
        assert_eq!(ucb1_choice_among(&tried, 1.4, 1.0, l), Action::Slower);
        // The full set is the plain rule.
        assert_eq!(
            ucb1_choice_among(&tried, 1.4, 1.0, ActionSet::ALL),
            ucb1_choice(&tried, 1.4, 1.0)
        );
    }

    #[test]
    fn q_scale_of_the_defaults() {
        let q = SearchConfig::default().q_scale();
        assert!((q - 9.561_792).abs() < 1e-4, "{q}");
    }
}
