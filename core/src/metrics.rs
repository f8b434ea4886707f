//! Evaluation metrics (SPEC §9): ADE, FDE, success, success rate, relation
//! prediction accuracy, and mean with a 95 % Student-t interval — all
//! streaming, in fixed memory.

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
    /// Largest final displacement `delta` of a successful episode, m (2.0).
    pub delta: f32,
}

impl Default for MetricsConfig {
    fn default() -> Self {
        MetricsConfig { delta: 2.0 }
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

/// Two-sided 97.5 % quantiles of Student's t for 1..=30 degrees of freedom.
const T_975: [f64; 30] = [
    12.706, 4.303, 3.182, 2.776, 2.571, 2.447, 2.365, 2.306, 2.262, 2.228, 2.201, 2.179, 2.160,
    2.145, 2.131, 2.120, 2.110, 2.101, 2.093, 2.086, 2.080, 2.074, 2.069, 2.064, 2.060, 2.056,
    2.052, 2.048, 2.045, 2.042,
];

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
        if !x.is_finite() {
            return Err(MetricsError::NonFinite);
        }
        let x = f64::from(x);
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
        if self.count == 0 {
            Err(MetricsError::Empty)
        } else {
            Ok(self.mean as f32)
        }
    }

    /// Half-width of the 95 % interval of the mean; 0 for one sample.
    pub fn half_width(&self) -> Result<f32, MetricsError> {
        match self.count {
            0 => Err(MetricsError::Empty),
            1 => Ok(0.0),
            n => {
                let df = (n - 1) as usize;
                let t = T_975.get(df - 1).copied().unwrap_or(1.960);
                let sd = (self.m2 / f64::from(n - 1)).max(0.0);
                let se = libm::sqrt(sd / f64::from(n));
                Ok((t * se) as f32)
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
        // sd = 1.2910, se = 0.6455, t(3) = 3.182.
        assert!((m.half_width().unwrap_or(0.0) - 3.182 * 0.645_497).abs() < 1e-4);
    }
}
