//! Trust in the LLM's answers: commonsense trust (SPEC §3), kinematic trust
//! (SPEC §4), the gate (SPEC §5), and the per-neighbour trust table with its
//! update and the scalar `C_t` (SPEC §6).

use crate::{VehicleId, math};
use core::fmt;
use postcard::experimental::max_size::MaxSize;
use serde::{Deserialize, Serialize};

/// Why a trust value could not be computed. Nothing is changed when one is
/// returned.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum TrustError {
    /// An input or parameter was NaN or infinite.
    NonFinite,
    /// `M = 0`: no query was made, so no share of answers exists.
    NoQueries,
    /// More answers were counted than queries were made.
    TooManyAnswers,
    /// Lists that must be parallel have different lengths.
    LengthMismatch,
    /// The same vehicle appears twice in one cycle's input.
    DuplicateVehicle(VehicleId),
    /// Every slot of the trust table holds a vehicle observed this cycle.
    TableFull,
}

impl fmt::Display for TrustError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            TrustError::NonFinite => f.write_str("non-finite input or parameter"),
            TrustError::NoQueries => f.write_str("no query was made (M = 0)"),
            TrustError::TooManyAnswers => f.write_str("more answers than queries"),
            TrustError::LengthMismatch => f.write_str("parallel lists differ in length"),
            TrustError::DuplicateVehicle(id) => {
                write!(f, "vehicle {id} appears twice in one cycle")
            }
            TrustError::TableFull => {
                f.write_str("trust table full of vehicles observed this cycle")
            }
        }
    }
}

/// Trust hyper-parameters with SPEC's defaults (SPEC §3–§6).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct TrustConfig {
    /// Entropy penalty `alpha_llm` of commonsense trust (SPEC §3), 0.3.
    pub alpha_llm: f32,
    /// Weights `w1..w4` of speed, acceleration, heading and lane (SPEC §4), 0.25 each.
    pub weights: [f32; 4],
    /// Acceleration sensitivity `lambda_acc`, 1/(m/s²) (SPEC §4), 0.5.
    pub lambda_acc: f32,
    /// Speed normaliser `v_max`, m/s (SPEC §4), 40.
    pub v_max: f32,
    /// Gate threshold `eta` (SPEC §5), 0.8.
    pub eta: f32,
    /// Gate steepness `kappa` (SPEC §5), 20.
    pub kappa: f32,
    /// Slowest decay `gamma_decay` of the update (SPEC §6), 0.95.
    pub gamma_decay: f32,
    /// Prior trust `c0` that unobserved trust relaxes to (SPEC §6), 0.5.
    pub c0: f32,
    /// Reward sensitivity `kappa_r` of the decay (SPEC §6), 5.
    pub kappa_r: f32,
}

impl Default for TrustConfig {
    fn default() -> Self {
        TrustConfig {
            alpha_llm: 0.3,
            weights: [0.25; 4],
            lambda_acc: 0.5,
            v_max: 40.0,
            eta: 0.8,
            kappa: 20.0,
            gamma_decay: 0.95,
            c0: 0.5,
            kappa_r: 5.0,
        }
    }
}

impl TrustConfig {
    fn is_finite(&self) -> bool {
        let scalars = [
            self.alpha_llm,
            self.lambda_acc,
            self.v_max,
            self.eta,
            self.kappa,
            self.gamma_decay,
            self.c0,
            self.kappa_r,
        ];
        scalars
            .iter()
            .chain(self.weights.iter())
            .all(|v| v.is_finite())
    }
}

fn all_finite(values: &[f32]) -> Result<(), TrustError> {
    if values.iter().all(|v| v.is_finite()) {
        Ok(())
    } else {
        Err(TrustError::NonFinite)
    }
}

pub use crate::vocab::RelationVotes;

/// Commonsense trust `c_i` of one vehicle from its votes over `m` queries
/// (SPEC §3): `clamp01(max_k p_k - alpha_llm * H)`, 0 without any vote.
pub fn commonsense_trust(
    votes: &RelationVotes,
    m: u16,
    config: &TrustConfig,
) -> Result<f32, TrustError> {
    if m == 0 {
        return Err(TrustError::NoQueries);
    }
    if votes.total() > u32::from(m) {
        return Err(TrustError::TooManyAnswers);
    }
    all_finite(&[config.alpha_llm])?;
    let m = f32::from(m);
    let mut best = 0.0f32;
    let mut entropy = 0.0f32;
    for &n in votes.counts.iter().filter(|&&n| n > 0) {
        let p = f32::from(n) / m;
        best = best.max(p);
        entropy -= p * math::ln(p);
    }
    if best == 0.0 {
        return Ok(0.0);
    }
    Ok(math::clamp01(best - config.alpha_llm * entropy))
}

/// The mean of per-vehicle commonsense trust, `c_llm` (SPEC §3); 0 for no
/// vehicle.
#[must_use]
pub fn mean_trust(values: &[f32]) -> f32 {
    if values.is_empty() {
        return 0.0;
    }
    values.iter().sum::<f32>() / values.len() as f32
}

/// A vehicle state as kinematic trust compares it (SPEC §4).
#[derive(Clone, Copy, Debug, PartialEq, Default, Serialize, Deserialize, MaxSize)]
pub struct KinematicState {
    /// Speed, m/s.
    pub speed: f32,
    /// Longitudinal acceleration, m/s².
    pub accel: f32,
    /// Heading, rad.
    pub heading: f32,
    /// Lane id (highway-env's lane index on the road).
    pub lane: i32,
}

/// Kinematic trust `c_kin` of a predicted state against an observed one
/// (SPEC §4).
pub fn kinematic_trust(
    predicted: &KinematicState,
    observed: &KinematicState,
    config: &TrustConfig,
) -> Result<f32, TrustError> {
    all_finite(&[
        predicted.speed,
        predicted.accel,
        predicted.heading,
        observed.speed,
        observed.accel,
        observed.heading,
    ])?;
    if !config.is_finite() || config.v_max == 0.0 {
        return Err(TrustError::NonFinite);
    }
    let [w1, w2, w3, w4] = config.weights;
    let speed = (1.0 - math::abs(predicted.speed - observed.speed) / config.v_max).max(0.0);
    let accel = math::exp(-config.lambda_acc * math::abs(predicted.accel - observed.accel));
    // cos(a - b) expanded, so that two finite headings never overflow into
    // cos(inf) = NaN. `sin_cos` gives exactly `sin` and `cos`, in one call.
    let (sin_p, cos_p) = math::sin_cos(predicted.heading);
    let (sin_o, cos_o) = math::sin_cos(observed.heading);
    let heading = cos_p * cos_o + sin_p * sin_o;
    let lane = if predicted.lane == observed.lane {
        1.0
    } else {
        0.0
    };
    let c = w1 * speed + w2 * accel + w3 * heading + w4 * lane;
    if c.is_finite() {
        Ok(math::clamp01(c))
    } else {
        Err(TrustError::NonFinite)
    }
}

/// The gate `c_llm * σ(kappa (c_kin - eta))` (SPEC §5). Inputs are clamped
/// to `[0, 1]` first, so the result always lies in `[0, 1]`.
pub fn gate(c_llm: f32, c_kin: f32, config: &TrustConfig) -> Result<f32, TrustError> {
    all_finite(&[c_llm, c_kin, config.kappa, config.eta])?;
    let c =
        math::clamp01(c_llm) * math::sigmoid(config.kappa * (math::clamp01(c_kin) - config.eta));
    if c.is_finite() {
        Ok(math::clamp01(c))
    } else {
        Err(TrustError::NonFinite)
    }
}

/// The decay `gamma_t = gamma_decay + (1 - gamma_decay) σ(kappa_r (2r - 1))`
/// for the previous cycle's reward `r`, clamped to `[0, 1]` (SPEC §6.3).
pub fn decay(reward: f32, config: &TrustConfig) -> Result<f32, TrustError> {
    all_finite(&[reward, config.gamma_decay, config.kappa_r])?;
    let r = math::clamp01(reward);
    let g = config.gamma_decay
        + (1.0 - config.gamma_decay) * math::sigmoid(config.kappa_r * (2.0 * r - 1.0));
    Ok(math::clamp01(g))
}

/// One neighbour's trust pair `(c_i_llm, c_i_kin)`.
#[derive(Clone, Copy, Debug, PartialEq, Default, Serialize, Deserialize, MaxSize)]
pub struct TrustPair {
    /// Commonsense trust, in `[0, 1]`.
    pub llm: f32,
    /// Kinematic trust, in `[0, 1]`.
    pub kin: f32,
}

/// The update of one entry (SPEC §6.3, paper Eq. 13). `prev = None` is a
/// first sighting: the entry starts at the fresh values. `observed` is the
/// mask `m_i`; an unobserved entry keeps its kinematic trust and relaxes its
/// commonsense trust towards `c0`.
#[must_use]
pub fn update_pair(
    prev: Option<TrustPair>,
    fresh: TrustPair,
    observed: bool,
    gamma_t: f32,
    c0: f32,
) -> TrustPair {
    let Some(prev) = prev else {
        return fresh;
    };
    let (seen_llm, kin) = if observed {
        (fresh.llm, fresh.kin)
    } else {
        (prev.llm, prev.kin)
    };
    TrustPair {
        llm: math::clamp01(gamma_t * seen_llm + (1.0 - gamma_t) * c0),
        kin: math::clamp01(kin),
    }
}

/// Whether the update smooths over time (SPEC §6.3).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, Serialize, Deserialize)]
pub enum UpdateMode {
    /// Paper Eq. 13: decay towards `c0`, remembered across cycles.
    #[default]
    Adaptive,
    /// The "without adaptive update" ablation: this cycle's fresh values alone.
    FreshOnly,
}

/// This cycle's fresh trust of one observed neighbour (SPEC §6.1–§6.2).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct FreshTrust {
    /// The neighbour.
    pub id: VehicleId,
    /// Fresh values `(~c_i_llm, ~c_i_kin)`.
    pub trust: TrustPair,
}

/// Default number of neighbours a [`TrustTable`] tracks (the simulator's
/// default fleet).
pub const DEFAULT_TABLE_CAPACITY: usize = 32;

/// One slot of the [`TrustTable`].
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct TrustEntry {
    /// The neighbour.
    pub id: VehicleId,
    /// Its current trust pair.
    pub trust: TrustPair,
    /// The state the world model predicted for it at the next cycle
    /// (SPEC §6.2), if any.
    pub predicted: Option<KinematicState>,
    /// Cycle (of this table's counter) it was last observed in.
    pub last_seen: u32,
}

/// The per-neighbour trust table (SPEC §6), `N` slots in fixed memory.
///
/// When a new vehicle needs a slot and none is free, the entry observed
/// longest ago is evicted; if every entry was observed in this very cycle
/// the update is refused with [`TrustError::TableFull`] and nothing changes.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TrustTable<const N: usize = DEFAULT_TABLE_CAPACITY> {
    entries: heapless::Vec<TrustEntry, N>,
    cycle: u32,
}

impl<const N: usize> Default for TrustTable<N> {
    fn default() -> Self {
        TrustTable {
            entries: heapless::Vec::new(),
            cycle: 0,
        }
    }
}

impl<const N: usize> TrustTable<N> {
    /// An empty table.
    #[must_use]
    pub fn new() -> Self {
        Self::default()
    }

    /// Number of vehicles held.
    #[must_use]
    pub fn len(&self) -> usize {
        self.entries.len()
    }

    /// Whether no vehicle is held.
    #[must_use]
    pub fn is_empty(&self) -> bool {
        self.entries.is_empty()
    }

    /// The entry of a vehicle.
    #[must_use]
    pub fn get(&self, id: VehicleId) -> Option<&TrustEntry> {
        self.entries.iter().find(|e| e.id == id)
    }

    /// All entries, in slot order.
    pub fn iter(&self) -> impl Iterator<Item = &TrustEntry> {
        self.entries.iter()
    }

    /// Forgets every vehicle.
    pub fn clear(&mut self) {
        self.entries.clear();
        self.cycle = 0;
    }

    /// Replaces every entry's prediction with `predict(id)` (SPEC §6.2: one
    /// cycle ahead, never older): an entry the world model cannot predict
    /// now — a vehicle out of view — keeps none, so on its return it is
    /// compared with itself (`P = O`), not with a state from cycles ago.
    pub fn refresh_predictions(
        &mut self,
        mut predict: impl FnMut(VehicleId) -> Option<KinematicState>,
    ) {
        for entry in self.entries.iter_mut() {
            entry.predicted = predict(entry.id);
        }
    }

    /// Per-relation trust `c_0i = gate(c_i_llm, c_i_kin)` of `id` (SPEC §6.4).
    pub fn relation_trust(
        &self,
        id: VehicleId,
        config: &TrustConfig,
    ) -> Option<Result<f32, TrustError>> {
        self.get(id).map(|e| gate(e.trust.llm, e.trust.kin, config))
    }

    /// One cycle's update (SPEC §6.3) with this cycle's observed neighbours
    /// and the previous cycle's reward. Vehicles not in `fresh` are the
    /// unobserved (`m_i = 0`). Returns `gamma_t`. Validates everything before
    /// it changes anything.
    pub fn update(
        &mut self,
        fresh: &[FreshTrust],
        reward: f32,
        mode: UpdateMode,
        config: &TrustConfig,
    ) -> Result<f32, TrustError> {
        let gamma_t = decay(reward, config)?;
        all_finite(&[config.c0])?;
        let mut newcomers = 0usize;
        for (i, f) in fresh.iter().enumerate() {
            all_finite(&[f.trust.llm, f.trust.kin])?;
            if fresh.iter().take(i).any(|g| g.id == f.id) {
                return Err(TrustError::DuplicateVehicle(f.id));
            }
            if self.get(f.id).is_none() {
                newcomers += 1;
            }
        }
        // Entries to evict are counted only when the free slots do not suffice.
        let free = N.saturating_sub(self.entries.len());
        if newcomers > free {
            let evictable = self
                .entries
                .iter()
                .filter(|e| !fresh.iter().any(|f| f.id == e.id))
                .count();
            if newcomers > free + evictable {
                return Err(TrustError::TableFull);
            }
        }

        self.cycle = self.cycle.wrapping_add(1);
        let cycle = self.cycle;
        for entry in self.entries.iter_mut() {
            let seen = fresh.iter().find(|f| f.id == entry.id);
            let (observed, fresh_pair) = match seen {
                Some(f) => (true, f.trust),
                None => (false, entry.trust),
            };
            entry.trust = match mode {
                UpdateMode::Adaptive => {
                    update_pair(Some(entry.trust), fresh_pair, observed, gamma_t, config.c0)
                }
                UpdateMode::FreshOnly => fresh_pair,
            };
            if observed {
                entry.last_seen = cycle;
            }
        }
        for f in fresh {
            if self.entries.iter().any(|e| e.id == f.id) {
                continue;
            }
            let entry = TrustEntry {
                id: f.id,
                trust: TrustPair {
                    llm: math::clamp01(f.trust.llm),
                    kin: math::clamp01(f.trust.kin),
                },
                predicted: None,
                last_seen: cycle,
            };
            if self.entries.is_full() {
                self.evict_stalest(cycle);
            }
            // Capacity was checked above, so the push finds room.
            if self.entries.push(entry).is_err() {
                return Err(TrustError::TableFull);
            }
        }
        Ok(gamma_t)
    }

    fn evict_stalest(&mut self, cycle: u32) {
        let stalest = self
            .entries
            .iter()
            .enumerate()
            .filter(|(_, e)| e.last_seen != cycle)
            .min_by_key(|(_, e)| e.last_seen)
            .map(|(i, _)| i);
        // `swap_remove` by hand (heapless's holds a panic for an index past
        // the end): the last entry takes the place of the removed one.
        if let Some(i) = stalest
            && let Some(last) = self.entries.pop()
            && let Some(slot) = self.entries.get_mut(i)
        {
            *slot = last;
        }
    }
}

/// Scalar trust `C_t = gate(mean_i c_0i, c_kin)` (SPEC §6.6): the mean over
/// the given per-relation trusts, `c0` when there are none.
pub fn scalar_trust(
    relation_trust: &[f32],
    c_kin: f32,
    config: &TrustConfig,
) -> Result<f32, TrustError> {
    all_finite(relation_trust)?;
    let mean = if relation_trust.is_empty() {
        config.c0
    } else {
        mean_trust(relation_trust)
    };
    gate(mean, c_kin, config)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Relation;

    fn votes(list: &[Relation]) -> RelationVotes {
        let mut v = RelationVotes::default();
        list.iter().for_each(|r| v.add(*r));
        v
    }

    #[test]
    fn unanimous_answers_are_fully_trusted() {
        let v = votes(&[Relation::Ahead; 5]);
        assert_eq!(commonsense_trust(&v, 5, &TrustConfig::default()), Ok(1.0));
    }

    #[test]
    fn five_different_answers_clamp_to_zero() {
        let v = votes(&[
            Relation::Ahead,
            Relation::Back,
            Relation::Left,
            Relation::Right,
            Relation::LeftAhead,
        ]);
        assert_eq!(commonsense_trust(&v, 5, &TrustConfig::default()), Ok(0.0));
    }

    #[test]
    fn a_split_vote_pays_its_entropy() {
        // 3 of 5 Ahead, 2 of 5 Back: 0.6 - 0.3 * H(0.6, 0.4).
        let v = votes(&[
            Relation::Ahead,
            Relation::Ahead,
            Relation::Ahead,
            Relation::Back,
            Relation::Back,
        ]);
        let h = -(0.6f32 * 0.6f32.ln() + 0.4f32 * 0.4f32.ln());
        let c = commonsense_trust(&v, 5, &TrustConfig::default()).unwrap_or(-1.0);
        assert!((c - (0.6 - 0.3 * h)).abs() < 1e-6, "{c}");
        assert_eq!(v.majority(), Some(Relation::Ahead));
    }

    #[test]
    fn silence_and_bad_counts() {
        let cfg = TrustConfig::default();
        assert_eq!(
            commonsense_trust(&RelationVotes::default(), 5, &cfg),
            Ok(0.0)
        );
        assert_eq!(
            commonsense_trust(&RelationVotes::default(), 0, &cfg),
            Err(TrustError::NoQueries)
        );
        assert_eq!(
            commonsense_trust(&votes(&[Relation::Ahead; 3]), 2, &cfg),
            Err(TrustError::TooManyAnswers)
        );
    }

    #[test]
    fn majority_ties_go_to_the_lower_index() {
        assert_eq!(
            votes(&[Relation::RightBack, Relation::Left]).majority(),
            Some(Relation::Left)
        );
        assert_eq!(RelationVotes::default().majority(), None);
    }

    #[test]
    fn the_gate_keeps_what_spec_says() {
        let cfg = TrustConfig::default();
        let lane_only = gate(1.0, 0.75, &cfg).unwrap_or(0.0);
        let consistent = gate(1.0, 1.0, &cfg).unwrap_or(0.0);
        assert!((lane_only - 0.2689).abs() < 1e-3, "{lane_only}");
        assert!((consistent - 0.9820).abs() < 1e-3, "{consistent}");
        assert_eq!(gate(f32::NAN, 1.0, &cfg), Err(TrustError::NonFinite));
    }

    #[test]
    fn kinematic_trust_of_identical_and_lane_changed_states() {
        let cfg = TrustConfig::default();
        let s = KinematicState {
            speed: 25.0,
            accel: 0.5,
            heading: 0.1,
            lane: 1,
        };
        assert_eq!(kinematic_trust(&s, &s, &cfg), Ok(1.0));
        let moved = KinematicState { lane: 2, ..s };
        let c = kinematic_trust(&s, &moved, &cfg).unwrap_or(0.0);
        assert!((c - 0.75).abs() < 1e-6);
        let nan = KinematicState {
            speed: f32::INFINITY,
            ..s
        };
        assert_eq!(kinematic_trust(&s, &nan, &cfg), Err(TrustError::NonFinite));
    }

    #[test]
    fn a_crash_decays_fastest() {
        let cfg = TrustConfig::default();
        let crash = decay(0.0, &cfg).unwrap_or(1.0);
        let good = decay(1.0, &cfg).unwrap_or(0.0);
        assert!(crash < 0.951 && crash > 0.95, "{crash}");
        assert!(good > 0.99, "{good}");
    }

    #[test]
    fn table_update_follows_eq_13() {
        let cfg = TrustConfig::default();
        let mut table: TrustTable<2> = TrustTable::new();
        let first = [FreshTrust {
            id: 7,
            trust: TrustPair { llm: 0.9, kin: 0.8 },
        }];
        assert!(
            table
                .update(&first, 1.0, UpdateMode::Adaptive, &cfg)
                .is_ok()
        );
        assert_eq!(
            table.get(7).map(|e| e.trust),
            Some(TrustPair { llm: 0.9, kin: 0.8 })
        );

        // Unobserved next cycle: llm relaxes towards c0, kin stays.
        let g = table
            .update(&[], 0.0, UpdateMode::Adaptive, &cfg)
            .unwrap_or(0.0);
        let want = g * 0.9 + (1.0 - g) * 0.5;
        let got = table.get(7).map(|e| e.trust).unwrap_or_default();
        assert!((got.llm - want).abs() < 1e-6 && got.kin == 0.8);
    }

    #[test]
    fn a_full_table_evicts_the_stalest_or_refuses() {
        let cfg = TrustConfig::default();
        let pair = TrustPair { llm: 1.0, kin: 1.0 };
        let mut table: TrustTable<2> = TrustTable::new();
        let two = [
            FreshTrust { id: 1, trust: pair },
            FreshTrust { id: 2, trust: pair },
        ];
        assert!(table.update(&two, 1.0, UpdateMode::Adaptive, &cfg).is_ok());
        let three = [
            FreshTrust { id: 1, trust: pair },
            FreshTrust { id: 2, trust: pair },
            FreshTrust { id: 3, trust: pair },
        ];
        let before = table.clone();
        assert_eq!(
            table.update(&three, 1.0, UpdateMode::Adaptive, &cfg),
            Err(TrustError::TableFull)
        );
        assert_eq!(table, before, "a refused update changes nothing");
        // Vehicle 1 drops out of view, then a newcomer takes the stale slot of 2?
        assert!(
            table
                .update(
                    &[FreshTrust { id: 1, trust: pair }],
                    1.0,
                    UpdateMode::Adaptive,
                    &cfg
                )
                .is_ok()
        );
        assert!(
            table
                .update(
                    &[
                        FreshTrust { id: 1, trust: pair },
                        FreshTrust { id: 3, trust: pair }
                    ],
                    1.0,
                    UpdateMode::Adaptive,
                    &cfg
                )
                .is_ok()
        );
        assert!(table.get(2).is_none() && table.get(3).is_some() && table.get(1).is_some());
    }

    #[test]
    fn duplicates_are_refused() {
        let cfg = TrustConfig::default();
        let pair = TrustPair { llm: 1.0, kin: 1.0 };
        let mut table: TrustTable = TrustTable::new();
        let dup = [
            FreshTrust { id: 4, trust: pair },
            FreshTrust { id: 4, trust: pair },
        ];
        assert_eq!(
            table.update(&dup, 1.0, UpdateMode::Adaptive, &cfg),
            Err(TrustError::DuplicateVehicle(4))
        );
    }

    #[test]
    fn scalar_trust_without_neighbours_uses_c0() {
        let cfg = TrustConfig::default();
        let c = scalar_trust(&[], 1.0, &cfg).unwrap_or(0.0);
        assert!((c - 0.5 * math::sigmoid(20.0 * 0.2)).abs() < 1e-6);
    }

    #[test]
    fn the_default_table_size_is_pinned() {
        let size = core::mem::size_of::<TrustTable>();
        std::println!("size_of::<TrustTable>() at capacity 32 = {size} bytes");
        assert_eq!(core::mem::size_of::<TrustEntry>(), 36);
        // 32 entries, the vector's length (a usize) and the cycle counter, padded.
        #[cfg(target_pointer_width = "64")]
        assert_eq!(size, 1168);
    }
}
