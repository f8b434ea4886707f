//! Evaluation metrics (SPEC §9): the open-loop ADE, FDE and SR of each
//! cycle's plan (§9.2), closed-loop success (§9.1), success rate, relation
//! prediction accuracy, and mean with a 95 % Student-t interval at every
//! degree of freedom — all streaming, in fixed memory.

use crate::math;
use core::fmt;
use serde::{Deserialize, Serialize};

/// Why a metric could not be computed.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum MetricsError {
    /// A position was NaN or infinite.
    NonFinite,
    /// No sample yet: the metric is undefined.
    Empty,
    /// Planned and reference trajectories differ in length.
    LengthMismatch,
}

impl fmt::Display for MetricsError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            MetricsError::NonFinite => f.write_str("non-finite position"),
            MetricsError::Empty => f.write_str("no sample yet"),
            MetricsError::LengthMismatch => {
                f.write_str("planned and reference trajectories differ in length")
            }
        }
    }
}

/// Metric parameters (SPEC §9).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct MetricsConfig {
    /// Largest final displacement `delta` of an open-loop hit, m (2.0,
    /// SPEC §9.2).
    pub delta: f32,
    /// Open-loop horizon `H`, policy steps (5, SPEC §9.2).
    pub horizon: u8,
    /// Share of the reference driver's progress a successful episode needs
    /// (0.8, SPEC §9.1).
    pub progress_share: f32,
    /// Acceleration at or below which a frame counts as a hard brake, m/s²
    /// (−5, SPEC §9.1).
    pub hard_brake: f32,
}

impl Default for MetricsConfig {
    fn default() -> Self {
        MetricsConfig {
            delta: 2.0,
            horizon: 5,
            progress_share: 0.8,
            hard_brake: -5.0,
        }
    }
}

/// Streaming displacement errors of a planned trajectory against its
/// reference, one point pair per policy step (SPEC §9). Positions in m.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Displacement {
    sum: f64,
    count: u32,
    last: f32,
}

impl Displacement {
    /// No point yet.
    #[must_use]
    pub fn new() -> Self {
        Self::default()
    }

    /// Adds the planned point `p` and the reference point `g` of one step.
    pub fn push(&mut self, p: [f32; 2], g: [f32; 2]) -> Result<(), MetricsError> {
        if !p.iter().chain(g.iter()).all(|v| v.is_finite()) {
            return Err(MetricsError::NonFinite);
        }
        let (dx, dy) = (p[0] - g[0], p[1] - g[1]);
        let d = math::sqrt(dx * dx + dy * dy);
        self.sum += f64::from(d);
        self.count = self.count.saturating_add(1);
        self.last = d;
        Ok(())
    }

    /// Number of steps seen.
    #[must_use]
    pub fn len(&self) -> u32 {
        self.count
    }

    /// Whether no step was seen.
    #[must_use]
    pub fn is_empty(&self) -> bool {
        self.count == 0
    }

    /// Average displacement error, m.
    pub fn ade(&self) -> Result<f32, MetricsError> {
        if self.count == 0 {
            return Err(MetricsError::Empty);
        }
        Ok((self.sum / f64::from(self.count)) as f32)
    }

    /// Final displacement error, m.
    pub fn fde(&self) -> Result<f32, MetricsError> {
        if self.count == 0 {
            Err(MetricsError::Empty)
        } else {
            Ok(self.last)
        }
    }

    /// Success: no collision, not off road, and `FDE <= delta` (SPEC §9).
    pub fn success(
        &self,
        collided: bool,
        off_road: bool,
        config: &MetricsConfig,
    ) -> Result<bool, MetricsError> {
        Ok(!collided && !off_road && self.fde()? <= config.delta)
    }
}

/// ADE and FDE of two whole trajectories (SPEC §9).
pub fn displacement(
    planned: &[[f32; 2]],
    reference: &[[f32; 2]],
) -> Result<Displacement, MetricsError> {
    if planned.len() != reference.len() {
        return Err(MetricsError::LengthMismatch);
    }
    let mut d = Displacement::new();
    for (p, g) in planned.iter().zip(reference) {
        d.push(*p, *g)?;
    }
    Ok(d)
}

/// ADE and FDE of one planning cycle (SPEC §9.2): the plan's predicted
/// positions `p_{t,1..}` against the reference's `g_{t,1..}` from the same
/// state, both cut to their common length (a log or an episode that ends
/// before `H`). [`MetricsError::Empty`] when either is empty.
pub fn cycle_displacement(
    planned: &[[f32; 2]],
    reference: &[[f32; 2]],
) -> Result<Displacement, MetricsError> {
    let n = planned.len().min(reference.len());
    match (planned.get(..n), reference.get(..n)) {
        (Some(p), Some(g)) if n > 0 => displacement(p, g),
        _ => Err(MetricsError::Empty),
    }
}

/// The open-loop figures of a set of planning cycles (SPEC §9.2): ADE and
/// FDE as means over the cycles, SR as the share of hits.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct OpenLoop {
    /// Cycles scored.
    pub cycles: u32,
    /// Sum of the cycles' ADE, m.
    pub ade_sum: f64,
    /// Sum of the cycles' FDE, m.
    pub fde_sum: f64,
    /// Cycles that hit: `FDE <= delta` and `clean`.
    pub hits: u32,
}

impl OpenLoop {
    /// Adds one cycle: its displacement and whether the ego neither crashed
    /// nor left the road in the `H` steps after it (`clean`). Returns
    /// whether the cycle hit.
    pub fn push(
        &mut self,
        cycle: &Displacement,
        clean: bool,
        config: &MetricsConfig,
    ) -> Result<bool, MetricsError> {
        let (ade, fde) = (cycle.ade()?, cycle.fde()?);
        let hit = clean && fde <= config.delta;
        self.cycles = self.cycles.saturating_add(1);
        self.ade_sum += f64::from(ade);
        self.fde_sum += f64::from(fde);
        if hit {
            self.hits = self.hits.saturating_add(1);
        }
        Ok(hit)
    }

    /// Adds another tally.
    pub fn merge(&mut self, other: OpenLoop) {
        self.cycles = self.cycles.saturating_add(other.cycles);
        self.ade_sum += other.ade_sum;
        self.fde_sum += other.fde_sum;
        self.hits = self.hits.saturating_add(other.hits);
    }

    fn per_cycle(&self, sum: f64) -> Result<f64, MetricsError> {
        if self.cycles == 0 {
            Err(MetricsError::Empty)
        } else {
            Ok(sum / f64::from(self.cycles))
        }
    }

    /// Mean ADE over the cycles, m.
    pub fn ade(&self) -> Result<f64, MetricsError> {
        self.per_cycle(self.ade_sum)
    }

    /// Mean FDE over the cycles, m.
    pub fn fde(&self) -> Result<f64, MetricsError> {
        self.per_cycle(self.fde_sum)
    }

    /// Share of hits, in `[0, 1]`.
    pub fn sr(&self) -> Result<f64, MetricsError> {
        self.per_cycle(f64::from(self.hits))
    }
}

/// Closed-loop success of an episode (SPEC §9.1): no crash, still on the
/// road, progress at least `progress_share` of the reference driver's over
/// the same episode, and — where the scenario has a goal (intersection:
/// highway-env's `has_arrived`) — `arrived` at the end.
#[must_use]
pub fn closed_loop_success(
    crashed: bool,
    off_road: bool,
    progress: f32,
    progress_ref: f32,
    arrived: Option<bool>,
    config: &MetricsConfig,
) -> bool {
    !crashed
        && !off_road
        && progress >= config.progress_share * progress_ref
        && arrived.unwrap_or(true)
}

/// A share of successes: success rate (SR) over episodes, or relation
/// prediction accuracy (RPA) over parsed pairs (SPEC §2, §9).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Rate {
    /// Trials that succeeded.
    pub hits: u32,
    /// Trials in all.
    pub trials: u32,
}

impl Rate {
    /// Counts one trial.
    pub fn push(&mut self, hit: bool) {
        self.trials = self.trials.saturating_add(1);
        if hit {
            self.hits = self.hits.saturating_add(1);
        }
    }

    /// Adds another tally.
    pub fn merge(&mut self, other: Rate) {
        self.hits = self.hits.saturating_add(other.hits);
        self.trials = self.trials.saturating_add(other.trials);
    }

    /// `hits / trials`; [`MetricsError::Empty`] without trials.
    pub fn value(&self) -> Result<f32, MetricsError> {
        if self.trials == 0 {
            return Err(MetricsError::Empty);
        }
        Ok((f64::from(self.hits) / f64::from(self.trials)) as f32)
    }
}

/// The regularised incomplete beta function `I_x(a, b)` for `a, b > 0`
/// and `x` in `[0, 1]`, by Lentz's continued fraction (Numerical Recipes
/// §6.4); about 1e-14 relative here.
fn incomplete_beta(a: f64, b: f64, x: f64) -> f64 {
    if x <= 0.0 {
        return 0.0;
    }
    if x >= 1.0 {
        return 1.0;
    }
    let ln_front = libm::lgamma(a + b) - libm::lgamma(a) - libm::lgamma(b)
        + a * libm::log(x)
        + b * libm::log(1.0 - x);
    let front = libm::exp(ln_front);
    if x < (a + 1.0) / (a + b + 2.0) {
        front * beta_fraction(a, b, x) / a
    } else {
        1.0 - front * beta_fraction(b, a, 1.0 - x) / b
    }
}

/// The continued fraction of [`incomplete_beta`].
fn beta_fraction(a: f64, b: f64, x: f64) -> f64 {
    const TINY: f64 = 1e-300;
    const EPS: f64 = 1e-15;
    let guard = |v: f64| if libm::fabs(v) < TINY { TINY } else { v };
    let (qab, qap, qam) = (a + b, a + 1.0, a - 1.0);
    let mut c = 1.0;
    let mut d = 1.0 / guard(1.0 - qab * x / qap);
    let mut h = d;
    for m in 1..=300u32 {
        let m = f64::from(m);
        let m2 = 2.0 * m;
        let aa = m * (b - m) * x / ((qam + m2) * (a + m2));
        d = 1.0 / guard(1.0 + aa * d);
        c = guard(1.0 + aa / c);
        h *= d * c;
        let aa = -(a + m) * (qab + m) * x / ((a + m2) * (qap + m2));
        d = 1.0 / guard(1.0 + aa * d);
        c = guard(1.0 + aa / c);
        let step = d * c;
        h *= step;
        if libm::fabs(step - 1.0) < EPS {
            break;
        }
    }
    h
}

/// Student's t distribution function at `t` with `df` degrees of freedom.
fn student_t_cdf(t: f64, df: f64) -> f64 {
    let tail = 0.5 * incomplete_beta(df / 2.0, 0.5, df / (df + t * t));
    if t >= 0.0 { 1.0 - tail } else { tail }
}

/// The `p` quantile of Student's t distribution with `df` degrees of
/// freedom (SPEC §9.2's intervals use `p = 0.975`), exact to about 1e-9 at
/// every `df`: bisection on the distribution function, computed through
/// the regularised incomplete beta function. [`MetricsError::Empty`] for
/// `df = 0`, [`MetricsError::NonFinite`] for `p` outside `(0, 1)`.
pub fn student_t_quantile(p: f64, df: u32) -> Result<f64, MetricsError> {
    if df == 0 {
        return Err(MetricsError::Empty);
    }
    if !(p > 0.0 && p < 1.0) {
        return Err(MetricsError::NonFinite);
    }
    let nu = f64::from(df);
    let upper = if p >= 0.5 { p } else { 1.0 - p };
    let mut hi = 1.0;
    while student_t_cdf(hi, nu) < upper && hi < 1e12 {
        hi *= 2.0;
    }
    let mut lo = 0.0;
    for _ in 0..200 {
        let mid = 0.5 * (lo + hi);
        if student_t_cdf(mid, nu) < upper {
            lo = mid;
        } else {
            hi = mid;
        }
        if hi - lo <= 1e-12 * hi {
            break;
        }
    }
    let t = 0.5 * (lo + hi);
    Ok(if p >= 0.5 { t } else { -t })
}

/// Running mean and variance (Welford) with the 95 % Student-t interval of
/// the mean, as the paper's tables report over seeds (SPEC §9).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct MeanInterval {
    count: u32,
    mean: f64,
    m2: f64,
}

impl MeanInterval {
    /// No sample yet.
    #[must_use]
    pub fn new() -> Self {
        Self::default()
    }

    /// Adds one sample.
    pub fn push(&mut self, x: f32) -> Result<(), MetricsError> {
        self.push_f64(f64::from(x))
    }

    /// Adds one sample given in `f64`.
    pub fn push_f64(&mut self, x: f64) -> Result<(), MetricsError> {
        if !x.is_finite() {
            return Err(MetricsError::NonFinite);
        }
        self.count = self.count.saturating_add(1);
        let delta = x - self.mean;
        self.mean += delta / f64::from(self.count);
        self.m2 += delta * (x - self.mean);
        Ok(())
    }

    /// Number of samples.
    #[must_use]
    pub fn len(&self) -> u32 {
        self.count
    }

    /// Whether there is no sample.
    #[must_use]
    pub fn is_empty(&self) -> bool {
        self.count == 0
    }

    /// The mean.
    pub fn mean(&self) -> Result<f32, MetricsError> {
        self.mean_f64().map(|m| m as f32)
    }

    /// The mean, in `f64`.
    pub fn mean_f64(&self) -> Result<f64, MetricsError> {
        if self.count == 0 {
            Err(MetricsError::Empty)
        } else {
            Ok(self.mean)
        }
    }

    /// Half-width of the 95 % interval of the mean (Student's t quantile
    /// at `n - 1` degrees of freedom, SPEC §9.2); 0 for one sample.
    pub fn half_width(&self) -> Result<f32, MetricsError> {
        self.half_width_f64().map(|h| h as f32)
    }

    /// [`MeanInterval::half_width`] in `f64`.
    pub fn half_width_f64(&self) -> Result<f64, MetricsError> {
        match self.count {
            0 => Err(MetricsError::Empty),
            1 => Ok(0.0),
            n => {
                let t = student_t_quantile(0.975, n - 1)?;
                let variance = (self.m2 / f64::from(n - 1)).max(0.0);
                Ok(t * libm::sqrt(variance / f64::from(n)))
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ade_fde_and_success() {
        let planned = [[0.0, 0.0], [3.0, 4.0], [10.0, 0.0]];
        let reference = [[0.0, 0.0], [0.0, 0.0], [10.0, 1.5]];
        let d = displacement(&planned, &reference).unwrap_or_default();
        assert!((d.ade().unwrap_or(0.0) - (0.0 + 5.0 + 1.5) / 3.0).abs() < 1e-6);
        assert_eq!(d.fde(), Ok(1.5));
        let cfg = MetricsConfig::default();
        assert_eq!(d.success(false, false, &cfg), Ok(true));
        assert_eq!(d.success(true, false, &cfg), Ok(false));
        assert_eq!(d.success(false, true, &cfg), Ok(false));
        assert_eq!(Displacement::new().ade(), Err(MetricsError::Empty));
        assert_eq!(
            displacement(&planned, &reference[..2]).err(),
            Some(MetricsError::LengthMismatch)
        );
        assert_eq!(
            Displacement::new().push([f32::NAN, 0.0], [0.0, 0.0]),
            Err(MetricsError::NonFinite)
        );
    }

    #[test]
    fn rates_and_intervals() {
        let mut sr = Rate::default();
        [true, false, true, true].iter().for_each(|h| sr.push(*h));
        assert_eq!(sr.value(), Ok(0.75));
        let mut m = MeanInterval::new();
        for x in [1.0, 2.0, 3.0, 4.0] {
            assert!(m.push(x).is_ok());
        }
        assert_eq!(m.mean(), Ok(2.5));
        // sd = 1.2910, se = 0.6455, t(3) = 3.182 446.
        assert!((m.half_width().unwrap_or(0.0) - 3.182_446 * 0.645_497).abs() < 1e-5);
    }

    #[test]
    fn t_quantiles_at_every_degree_of_freedom() {
        // Reference values: qt(0.975, df) to 9 significant digits (mpmath).
        let table = [
            (1, 12.706_204_7),
            (2, 4.302_652_73),
            (3, 3.182_446_31),
            (10, 2.228_138_85),
            (29, 2.045_229_64),
            (30, 2.042_272_46),
            (31, 2.039_513_45),
            (40, 2.021_075_39),
            (60, 2.000_297_82),
            (100, 1.983_971_52),
            (1000, 1.962_339_08),
            (100_000, 1.959_987_71),
        ];
        for (df, want) in table {
            let t = student_t_quantile(0.975, df).unwrap_or(0.0);
            assert!((t - want).abs() < 1e-6, "df {df}: {t} vs {want}");
        }
        // The lower tail is the upper one mirrored; the median is 0.
        let lo = student_t_quantile(0.025, 7).unwrap_or(0.0);
        let hi = student_t_quantile(0.975, 7).unwrap_or(0.0);
        assert!(
            (lo + hi).abs() < 1e-9 && hi > 2.36 && hi < 2.37,
            "{lo} {hi}"
        );
        assert!(student_t_quantile(0.5, 4).unwrap_or(1.0).abs() < 1e-9);
        assert_eq!(student_t_quantile(0.975, 0), Err(MetricsError::Empty));
        assert_eq!(student_t_quantile(1.0, 3), Err(MetricsError::NonFinite));
        assert_eq!(
            student_t_quantile(f64::NAN, 3),
            Err(MetricsError::NonFinite)
        );
    }

    #[test]
    fn the_interval_of_many_samples_uses_their_own_quantile() {
        // 41 samples: df = 40, t = 2.0211, not the normal 1.960.
        let mut m = MeanInterval::new();
        for k in 0..41 {
            assert!(m.push(if k % 2 == 0 { 1.0 } else { 0.0 }).is_ok());
        }
        let n = 41.0f64;
        let mean = 21.0 / n;
        let var = (21.0 * (1.0 - mean).powi(2) + 20.0 * mean.powi(2)) / (n - 1.0);
        let want = 2.021_075_39 * (var / n).sqrt();
        let got = f64::from(m.half_width().unwrap_or(0.0));
        assert!((got - want).abs() < 1e-6, "{got} vs {want}");
    }

    #[test]
    fn a_cycle_is_cut_to_the_common_length_and_hits_only_when_clean() {
        let planned = [[1.0, 0.0], [2.0, 0.0], [3.0, 0.0]];
        let reference = [[1.0, 0.0], [2.0, 1.5]];
        let d = cycle_displacement(&planned, &reference).unwrap_or_default();
        assert_eq!(d.len(), 2);
        assert_eq!(d.fde(), Ok(1.5));
        assert_eq!(
            cycle_displacement(&planned, &[]).err(),
            Some(MetricsError::Empty)
        );
        let cfg = MetricsConfig::default();
        let mut open = OpenLoop::default();
        assert_eq!(open.push(&d, true, &cfg), Ok(true));
        assert_eq!(open.push(&d, false, &cfg), Ok(false));
        let far = cycle_displacement(&[[0.0, 0.0]], &[[3.0, 4.0]]).unwrap_or_default();
        assert_eq!(open.push(&far, true, &cfg), Ok(false));
        assert_eq!(open.cycles, 3);
        assert_eq!(open.sr(), Ok(1.0 / 3.0));
        assert!((open.ade().unwrap_or(0.0) - (0.75 + 0.75 + 5.0) / 3.0).abs() < 1e-9);
        assert!((open.fde().unwrap_or(0.0) - (1.5 + 1.5 + 5.0) / 3.0).abs() < 1e-9);
        let mut both = OpenLoop::default();
        both.merge(open);
        both.merge(open);
        assert_eq!((both.cycles, both.hits), (6, 2));
        assert_eq!(OpenLoop::default().ade(), Err(MetricsError::Empty));
    }

    #[test]
    fn closed_loop_success_needs_progress_and_the_goal() {
        let cfg = MetricsConfig::default();
        assert!(closed_loop_success(false, false, 80.0, 100.0, None, &cfg));
        assert!(!closed_loop_success(false, false, 79.0, 100.0, None, &cfg));
        assert!(!closed_loop_success(true, false, 120.0, 100.0, None, &cfg));
        assert!(!closed_loop_success(false, true, 120.0, 100.0, None, &cfg));
        assert!(!closed_loop_success(
            false,
            false,
            120.0,
            100.0,
            Some(false),
            &cfg
        ));
        assert!(closed_loop_success(
            false,
            false,
            120.0,
            100.0,
            Some(true),
            &cfg
        ));
    }
}
