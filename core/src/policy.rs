//! The Dirichlet trust policy (SPEC §7, paper Eqs. 6 and 14): the LLM's
//! action votes become a prior, trust sharpens it, an EMA carries it across
//! cycles, and the search's `π` is its mean (profile `ctrail`) or one draw
//! per cycle (profile `paper`).

use crate::config::Profile;
use crate::rng::{uniform_open01, uniform01};
use crate::{Action, ActionSet, math};
use core::fmt;
use postcard::experimental::max_size::MaxSize;
use rand_core::Rng;
use serde::{Deserialize, Serialize};

/// A value per action, in SPEC §1 index order.
pub type ActionValues = [f32; Action::COUNT];

/// Why the policy could not be computed. Nothing changes when one is returned.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PolicyError {
    /// An input or parameter was NaN or infinite, an `alpha` negative, or
    /// every `alpha` zero.
    NonFinite,
    /// `M = 0`.
    NoQueries,
    /// More votes than queries.
    TooManyAnswers,
}

impl fmt::Display for PolicyError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            PolicyError::NonFinite => f.write_str("non-finite input, parameter or concentration"),
            PolicyError::NoQueries => f.write_str("no query was made (M = 0)"),
            PolicyError::TooManyAnswers => f.write_str("more action votes than queries"),
        }
    }
}

/// How the search's `π` comes from `alpha_t` (SPEC §7).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, Serialize, Deserialize, MaxSize)]
pub enum PriorRule {
    /// The mean `alpha_t / Σ alpha_t` (profile `ctrail`).
    #[default]
    Mean,
    /// One `Dirichlet(alpha_t)` draw per cycle (profile `paper`).
    Draw,
}

impl PriorRule {
    /// The name used in configuration files and logs (`mean`, `draw`).
    #[must_use]
    pub const fn name(self) -> &'static str {
        match self {
            PriorRule::Mean => "mean",
            PriorRule::Draw => "draw",
        }
    }
}

/// Policy hyper-parameters (SPEC §7). [`Default`] is the `ctrail`
/// profile's; [`PolicyConfig::for_profile`] gives either profile's.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct PolicyConfig {
    /// Floor `eps` of every offered action's share, 0.1.
    pub eps: f32,
    /// Trust sharpening `beta`, 1.5.
    pub beta: f32,
    /// EMA weight `gamma_diri` of the new target: 1.0 in `ctrail` (no EMA),
    /// 0.3 in `paper`.
    pub gamma_diri: f32,
    /// Mean or one draw: `Mean` in `ctrail`, `Draw` in `paper`.
    pub prior: PriorRule,
}

impl PolicyConfig {
    /// SPEC §7's defaults of `profile`.
    #[must_use]
    pub const fn for_profile(profile: Profile) -> Self {
        let (gamma_diri, prior) = match profile {
            Profile::Ctrail => (1.0, PriorRule::Mean),
            Profile::Paper => (0.3, PriorRule::Draw),
        };
        PolicyConfig {
            eps: 0.1,
            beta: 1.5,
            gamma_diri,
            prior,
        }
    }
}

impl Default for PolicyConfig {
    fn default() -> Self {
        Self::for_profile(Profile::Ctrail)
    }
}

pub use crate::vocab::ActionVotes;

/// The action prior `f(a) = count(a) / M + eps` for an action of `allowed`,
/// `0` for one the scene does not offer (SPEC §7; an empty set offers all).
pub fn action_prior(
    votes: &ActionVotes,
    m: u16,
    allowed: ActionSet,
    config: &PolicyConfig,
) -> Result<ActionValues, PolicyError> {
    if m == 0 {
        return Err(PolicyError::NoQueries);
    }
    if votes.total() > u32::from(m) {
        return Err(PolicyError::TooManyAnswers);
    }
    if !config.eps.is_finite() {
        return Err(PolicyError::NonFinite);
    }
    let m = f32::from(m);
    let allowed = allowed.or_all();
    let mut f = [0.0f32; Action::COUNT];
    for a in allowed.iter() {
        if let (Some(slot), Some(n)) = (f.get_mut(a.index()), votes.counts.get(a.index())) {
            *slot = f32::from(*n) / m + config.eps;
        }
    }
    Ok(f)
}

/// The target `alpha~(a) = f(a) (1 + beta C_t)` (SPEC §7).
pub fn dirichlet_target(
    prior: &ActionValues,
    trust: f32,
    config: &PolicyConfig,
) -> Result<ActionValues, PolicyError> {
    if !trust.is_finite() || !config.beta.is_finite() || prior.iter().any(|f| !f.is_finite()) {
        return Err(PolicyError::NonFinite);
    }
    let scale = 1.0 + config.beta * trust;
    Ok(prior.map(|f| f * scale))
}

/// `alpha / Σ alpha`; uniform when the sum is not positive.
#[must_use]
pub fn normalise(alpha: &ActionValues) -> ActionValues {
    let sum: f32 = alpha.iter().sum();
    if sum > 0.0 && sum.is_finite() {
        alpha.map(|a| a / sum)
    } else {
        [1.0 / Action::COUNT as f32; Action::COUNT]
    }
}

/// The Dirichlet concentration carried across cycles (SPEC §7).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct DirichletPolicy {
    alpha: Option<ActionValues>,
}

impl DirichletPolicy {
    /// A policy at `t = 0` (no concentration yet).
    #[must_use]
    pub fn new() -> Self {
        Self::default()
    }

    /// A policy that continues from a known `alpha_{t-1}`.
    #[must_use]
    pub fn with_alpha(alpha: ActionValues) -> Self {
        DirichletPolicy { alpha: Some(alpha) }
    }

    /// The current concentration `alpha_t`, once one cycle has run.
    #[must_use]
    pub fn alpha(&self) -> Option<ActionValues> {
        self.alpha
    }

    /// Forgets the history (back to `t = 0`).
    pub fn reset(&mut self) {
        self.alpha = None;
    }

    /// Moves `alpha_t` towards this cycle's target: the target itself at
    /// `t = 0` or with `smooth = false` (the "without adaptive update"
    /// ablation), otherwise the EMA with weight `gamma_diri`.
    pub fn update(
        &mut self,
        target: &ActionValues,
        smooth: bool,
        config: &PolicyConfig,
    ) -> Result<ActionValues, PolicyError> {
        if target.iter().any(|a| !a.is_finite() || *a < 0.0)
            || !target.iter().any(|a| *a > 0.0)
            || !config.gamma_diri.is_finite()
        {
            return Err(PolicyError::NonFinite);
        }
        let next = match (self.alpha, smooth) {
            (Some(prev), true) => blend(&prev, target, config.gamma_diri),
            _ => *target,
        };
        self.alpha = Some(next);
        Ok(next)
    }

    /// The mean `alpha_t / Σ alpha_t` (uniform at `t = 0`).
    #[must_use]
    pub fn mean(&self) -> ActionValues {
        normalise(&self.alpha.unwrap_or([1.0; Action::COUNT]))
    }

    /// `π` for this cycle by `config.prior`: the mean, or one Dirichlet
    /// draw (uniform at `t = 0` either way; only a draw takes from `rng`).
    pub fn pi<R: Rng + ?Sized>(&self, rng: &mut R, config: &PolicyConfig) -> ActionValues {
        match (self.alpha, config.prior) {
            (Some(alpha), PriorRule::Draw) => sample_dirichlet(&alpha, rng),
            _ => self.mean(),
        }
    }
}

/// `(1 - g) prev + g target`, element-wise (SPEC §7).
#[must_use]
pub fn blend(prev: &ActionValues, target: &ActionValues, gamma: f32) -> ActionValues {
    let mut out = *prev;
    for (o, t) in out.iter_mut().zip(target) {
        *o = (1.0 - gamma) * *o + gamma * t;
    }
    out
}

/// Most rejections Marsaglia–Tsang may take before the draw falls back to
/// the mean of its gamma (`d`); the acceptance rate is above 95 %, so a
/// sound generator never gets near it, and the loop stays bounded.
const MAX_REJECTIONS: u32 = 64;

/// A standard normal variate (Box–Muller, cosine branch).
pub fn standard_normal<R: Rng + ?Sized>(rng: &mut R) -> f32 {
    let u1 = uniform_open01(rng);
    let u2 = uniform01(rng);
    math::sqrt(-2.0 * math::ln(u1)) * math::cos(2.0 * core::f32::consts::PI * u2)
}

/// A `Gamma(shape, 1)` variate by Marsaglia and Tsang (2000); shapes below 1
/// use the boost `Gamma(shape + 1) U^(1/shape)`. Non-positive or non-finite
/// shapes give 0.
pub fn sample_gamma<R: Rng + ?Sized>(shape: f32, rng: &mut R) -> f32 {
    if !(shape.is_finite() && shape > 0.0) {
        return 0.0;
    }
    if shape < 1.0 {
        let boost = math::powf(uniform_open01(rng), 1.0 / shape);
        return sample_gamma(shape + 1.0, rng) * boost;
    }
    let d = shape - 1.0 / 3.0;
    let c = 1.0 / math::sqrt(9.0 * d);
    for _ in 0..MAX_REJECTIONS {
        let x = standard_normal(rng);
        let t = 1.0 + c * x;
        if t <= 0.0 {
            continue;
        }
        let v = t * t * t;
        let u = uniform_open01(rng);
        let x2 = x * x;
        if u < 1.0 - 0.0331 * x2 * x2 || math::ln(u) < 0.5 * x2 + d * (1.0 - v + math::ln(v)) {
            return d * v;
        }
    }
    d
}

/// One draw from `Dirichlet(alpha)`: normalised gamma variates (SPEC §7).
/// Falls back to the mean if every variate underflows to 0.
pub fn sample_dirichlet<R: Rng + ?Sized>(alpha: &ActionValues, rng: &mut R) -> ActionValues {
    let mut draw = [0.0f32; Action::COUNT];
    for (d, a) in draw.iter_mut().zip(alpha) {
        *d = sample_gamma(*a, rng);
    }
    let sum: f32 = draw.iter().sum();
    if sum > 0.0 && sum.is_finite() {
        draw.map(|g| g / sum)
    } else {
        normalise(alpha)
    }
}

/// `prior` on the actions of `allowed` only: the others get 0 and the rest
/// is scaled to sum to 1 again. The full set, or a set the prior gives no
/// weight, leaves it as it is.
#[must_use]
pub fn restricted(prior: &ActionValues, allowed: ActionSet) -> ActionValues {
    if allowed == ActionSet::ALL {
        return *prior;
    }
    let mut out = [0.0f32; Action::COUNT];
    let mut total = 0.0f32;
    for a in allowed.iter() {
        if let (Some(o), Some(p)) = (out.get_mut(a.index()), prior.get(a.index())) {
            *o = *p;
            total += *p;
        }
    }
    if !(total.is_finite() && total > 0.0) {
        return *prior;
    }
    for o in &mut out {
        *o /= total;
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_restricted_prior_leaves_out_what_is_not_offered() {
        let prior = [0.4, 0.1, 0.2, 0.2, 0.1];
        assert_eq!(restricted(&prior, ActionSet::ALL), prior);
        let r = restricted(&prior, ActionSet::LONGITUDINAL);
        assert_eq!((r[0], r[2]), (0.0, 0.0));
        assert!((r.iter().sum::<f32>() - 1.0).abs() < 1e-6);
        assert!((r[1] - 0.25).abs() < 1e-6 && (r[3] - 0.5).abs() < 1e-6);
        assert_eq!(
            restricted(&[0.5, 0.0, 0.5, 0.0, 0.0], ActionSet::LONGITUDINAL),
            [0.5, 0.0, 0.5, 0.0, 0.0]
        );
    }
    use crate::rng::Pcg32;
    use rand_core::SeedableRng;

    #[test]
    fn prior_target_and_ema_follow_spec() {
        let cfg = PolicyConfig::for_profile(Profile::Paper);
        let mut votes = ActionVotes::default();
        [Action::Faster, Action::Faster, Action::Idle]
            .iter()
            .for_each(|a| votes.add(*a));
        let f = action_prior(&votes, 5, ActionSet::ALL, &cfg).unwrap_or_default();
        assert_eq!(f, [0.1, 0.3, 0.1, 0.5, 0.1]);
        let target = dirichlet_target(&f, 0.5, &cfg).unwrap_or_default();
        assert!((target[3] - 0.5 * 1.75).abs() < 1e-6);

        let mut policy = DirichletPolicy::new();
        let first = policy.update(&target, true, &cfg).unwrap_or_default();
        assert_eq!(first, target, "t = 0 takes the target");
        let other = [1.0; 5];
        let second = policy.update(&other, true, &cfg).unwrap_or_default();
        assert!((second[0] - (0.7 * target[0] + 0.3)).abs() < 1e-6);
        assert_eq!(votes.majority(), Some(Action::Faster));
    }

    #[test]
    fn the_profiles_differ_in_the_ema_and_in_mean_or_draw() {
        let (ctrail, paper) = (
            PolicyConfig::for_profile(Profile::Ctrail),
            PolicyConfig::for_profile(Profile::Paper),
        );
        assert_eq!(PolicyConfig::default(), ctrail);
        assert_eq!((ctrail.gamma_diri, ctrail.prior), (1.0, PriorRule::Mean));
        assert_eq!((paper.gamma_diri, paper.prior), (0.3, PriorRule::Draw));
        let policy = DirichletPolicy::with_alpha([0.2, 3.0, 0.5, 8.0, 1.0]);
        let mut rng = Pcg32::seed_from_u64(5);
        assert_eq!(policy.pi(&mut rng, &ctrail), policy.mean());
        let untouched = rng;
        assert_ne!(policy.pi(&mut rng, &paper), policy.mean());
        assert_ne!(rng, untouched, "a draw takes from the RNG");
    }

    #[test]
    fn an_action_the_scene_does_not_offer_gets_no_share() {
        let cfg = PolicyConfig::default();
        let mut votes = ActionVotes::default();
        [Action::LaneLeft, Action::Faster, Action::Faster]
            .iter()
            .for_each(|a| votes.add(*a));
        let f = action_prior(&votes, 5, ActionSet::LONGITUDINAL, &cfg).unwrap_or_default();
        assert_eq!(f, [0.0, 0.1, 0.0, 0.5, 0.1]);
        let mut policy = DirichletPolicy::new();
        let alpha = policy.update(&f, true, &cfg).unwrap_or_default();
        assert_eq!(alpha, f, "zeros are a valid concentration");
        let mut rng = Pcg32::seed_from_u64(2);
        let draw = policy.pi(&mut rng, &PolicyConfig::for_profile(Profile::Paper));
        assert_eq!((draw[0], draw[2]), (0.0, 0.0));
        assert_eq!(
            policy.update(&[0.0; 5], true, &cfg),
            Err(PolicyError::NonFinite),
            "an all-zero concentration is refused"
        );
    }

    #[test]
    fn samples_lie_on_the_simplex_and_track_the_mean() {
        let mut rng = Pcg32::seed_from_u64(9);
        let alpha = [0.2, 3.0, 0.5, 8.0, 1.0];
        let mut mean = [0.0f32; 5];
        let n = 4000;
        for _ in 0..n {
            let d = sample_dirichlet(&alpha, &mut rng);
            assert!((d.iter().sum::<f32>() - 1.0).abs() < 1e-4);
            assert!(d.iter().all(|x| (0.0..=1.0).contains(x)));
            for (m, x) in mean.iter_mut().zip(d) {
                *m += x / n as f32;
            }
        }
        let want = normalise(&alpha);
        for (m, w) in mean.iter().zip(want) {
            assert!((m - w).abs() < 0.02, "{mean:?} vs {want:?}");
        }
    }

    #[test]
    fn bad_inputs_are_errors() {
        let cfg = PolicyConfig::default();
        assert_eq!(
            action_prior(&ActionVotes::default(), 0, ActionSet::ALL, &cfg),
            Err(PolicyError::NoQueries)
        );
        let mut policy = DirichletPolicy::new();
        assert_eq!(
            policy.update(&[f32::NAN; 5], true, &cfg),
            Err(PolicyError::NonFinite)
        );
        assert_eq!(policy.alpha(), None, "a refused update changes nothing");
        assert_eq!(sample_gamma(-1.0, &mut Pcg32::seed_from_u64(1)), 0.0);
    }
}
