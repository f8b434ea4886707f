//! The figures of an evaluation: per seed (SPEC §9.2: closed-loop figures
//! as the mean over the seed's episodes, open-loop ones over its episodes'
//! cycles), per cell (the mean over seeds with its 95 % Student-t
//! interval), and the merge of shards into the evaluation one run would
//! have made.

use super::grid::{Cell, Grid, Shard};
use crate::metrics::{EpisodeScore, Estimate};
use ctrail_core::metrics::OpenLoop;
use serde::{Deserialize, Serialize};
use std::fmt;

/// One seed of one cell: its episodes' scores.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SeedResult {
    /// The cell.
    pub cell: Cell,
    /// The seed.
    pub seed: u32,
    /// Its episodes, in order.
    pub episodes: Vec<EpisodeScore>,
}

/// The mean of `values` (`None` for none).
fn mean(values: impl Iterator<Item = f64>) -> Option<f64> {
    let (sum, n) = values.fold((0.0f64, 0u32), |(s, n), v| (s + v, n + 1));
    (n > 0).then(|| sum / f64::from(n))
}

/// A share of episodes, as a fraction.
fn share(episodes: &[EpisodeScore], f: impl Fn(&EpisodeScore) -> bool) -> Option<f64> {
    mean(episodes.iter().map(|e| if f(e) { 1.0 } else { 0.0 }))
}

impl SeedResult {
    /// Share of episodes that crashed.
    #[must_use]
    pub fn crash_rate(&self) -> Option<f64> {
        share(&self.episodes, |e| e.crashed)
    }

    /// Share of episodes that left the road.
    #[must_use]
    pub fn off_road_rate(&self) -> Option<f64> {
        share(&self.episodes, |e| e.off_road)
    }

    /// Closed-loop success rate `SR_cl` (SPEC §9.1).
    #[must_use]
    pub fn success_rate(&self) -> Option<f64> {
        share(&self.episodes, |e| e.success)
    }

    /// Mean return.
    #[must_use]
    pub fn total_reward(&self) -> Option<f64> {
        mean(self.episodes.iter().map(|e| e.total_reward))
    }

    /// Mean progress, m.
    #[must_use]
    pub fn progress(&self) -> Option<f64> {
        mean(self.episodes.iter().map(|e| e.progress))
    }

    /// Mean progress of the reference driver, m.
    #[must_use]
    pub fn progress_ref(&self) -> Option<f64> {
        mean(self.episodes.iter().map(|e| e.progress_ref))
    }

    /// Mean of the episodes' mean speeds, m/s.
    #[must_use]
    pub fn speed(&self) -> Option<f64> {
        mean(self.episodes.iter().map(|e| e.speed))
    }

    /// Mean hard-brake frames per episode.
    #[must_use]
    pub fn hard_brakes(&self) -> Option<f64> {
        mean(self.episodes.iter().map(|e| f64::from(e.hard_brakes)))
    }

    /// The open-loop tally of every cycle of every episode.
    #[must_use]
    pub fn open_loop(&self) -> OpenLoop {
        let mut all = OpenLoop::default();
        for e in &self.episodes {
            all.merge(e.open_loop);
        }
        all
    }

    /// Open-loop ADE over the episodes' cycles, m.
    #[must_use]
    pub fn ade(&self) -> Option<f64> {
        self.open_loop().ade().ok()
    }

    /// Open-loop FDE over the episodes' cycles, m.
    #[must_use]
    pub fn fde(&self) -> Option<f64> {
        self.open_loop().fde().ok()
    }

    /// Open-loop SR over the episodes' cycles, as a fraction.
    #[must_use]
    pub fn sr(&self) -> Option<f64> {
        self.open_loop().sr().ok()
    }

    /// Mean normalised entropy of the root visits from step 4, over every
    /// such cycle of the seed's episodes.
    #[must_use]
    pub fn spread(&self) -> Option<f64> {
        let (sum, n) = self
            .episodes
            .iter()
            .fold((0.0, 0u32), |(s, n), e| match e.spread {
                Some(v) => (s + v * f64::from(e.spread_cycles), n + e.spread_cycles),
                None => (s, n),
            });
        (n > 0).then(|| sum / f64::from(n))
    }

    /// Mean `C_t` at step `k` (0-based) over the episodes that reached it.
    #[must_use]
    pub fn trust_at(&self, k: usize) -> Option<f64> {
        mean(self.episodes.iter().filter_map(|e| e.trust.get(k).copied()))
    }

    /// Steps run over all episodes.
    #[must_use]
    pub fn steps(&self) -> u64 {
        self.episodes.iter().map(|e| u64::from(e.steps)).sum()
    }

    /// Cycles planned degraded over all episodes.
    #[must_use]
    pub fn degraded(&self) -> u64 {
        self.episodes.iter().map(|e| u64::from(e.degraded)).sum()
    }

    /// Sum of an optional count over the episodes; `None` when no episode
    /// has it.
    fn optional_sum(&self, f: impl Fn(&EpisodeScore) -> Option<u32>) -> Option<u64> {
        self.episodes
            .iter()
            .filter_map(&f)
            .map(u64::from)
            .reduce(|a, b| a + b)
    }

    /// Crashes the ego caused (the shield stream's measure).
    #[must_use]
    pub fn at_fault_crashes(&self) -> Option<u64> {
        self.optional_sum(|e| e.at_fault_crashes)
    }

    /// Shield vetoes over all episodes.
    #[must_use]
    pub fn vetoes(&self) -> Option<u64> {
        self.optional_sum(|e| e.vetoes)
    }

    /// Planning cycles in which the shield vetoed at least one action, over
    /// all episodes; `None` with the shield off.
    #[must_use]
    pub fn veto_cycles(&self) -> Option<u64> {
        self.optional_sum(|e| e.veto_cycles)
    }

    /// Planning cycles over all episodes (one `C_t` each).
    #[must_use]
    pub fn planning_cycles(&self) -> u64 {
        self.episodes
            .iter()
            .map(|e| u64::from(e.planning_cycles()))
            .sum()
    }

    /// Share of the planning cycles in which the shield vetoed at least one
    /// action (SPEC §11), a fraction in `[0, 1]`: [`SeedResult::veto_cycles`]
    /// over [`SeedResult::planning_cycles`] (the shield is a cell's axis, so
    /// it ran in every episode of the seed or in none); `None` with the
    /// shield off or without a cycle.
    #[must_use]
    pub fn veto_cycle_share(&self) -> Option<f64> {
        let vetoed = self.veto_cycles()?;
        let cycles = self.planning_cycles();
        (cycles > 0).then(|| vetoed as f64 / cycles as f64)
    }

    /// A count over all episodes, per episode.
    fn per_episode(&self, total: Option<u64>) -> Option<f64> {
        let n = self.episodes.len();
        total.filter(|_| n > 0).map(|t| t as f64 / n as f64)
    }

    /// Crashes the ego caused, per episode.
    #[must_use]
    pub fn at_fault_per_episode(&self) -> Option<f64> {
        self.per_episode(self.at_fault_crashes())
    }

    /// Shield vetoes per episode; `None` with the shield off.
    #[must_use]
    pub fn vetoes_per_episode(&self) -> Option<f64> {
        self.per_episode(self.vetoes())
    }
}

/// One cell's figures: each the mean over seeds with its 95 % interval.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CellSummary {
    /// The cell.
    pub cell: Cell,
    /// Seeds.
    pub seeds: usize,
    /// Episodes in all.
    pub episodes: usize,
    /// Episodes that crashed.
    pub crashes: usize,
    /// Crash rate.
    pub crash_rate: Option<Estimate>,
    /// Off-road rate.
    pub off_road_rate: Option<Estimate>,
    /// Closed-loop SR.
    pub success_rate: Option<Estimate>,
    /// Return.
    #[serde(rename = "return")]
    pub total_reward: Option<Estimate>,
    /// Progress, m.
    pub progress: Option<Estimate>,
    /// The reference driver's progress, m.
    pub progress_ref: Option<Estimate>,
    /// Mean speed, m/s.
    pub speed: Option<Estimate>,
    /// Hard-brake frames per episode.
    pub hard_brakes: Option<Estimate>,
    /// Open-loop ADE, m.
    pub ade: Option<Estimate>,
    /// Open-loop FDE, m.
    pub fde: Option<Estimate>,
    /// Open-loop SR.
    pub sr: Option<Estimate>,
    /// Root-visit spread from step 4.
    pub spread: Option<Estimate>,
    /// `C_t` per step (0-based) over seeds.
    pub trust: Vec<Option<Estimate>>,
    /// Crashes the ego caused (issue 12's at-fault measure), over every
    /// episode; `None` where no episode measured it.
    #[serde(default)]
    pub at_fault_crashes: Option<u64>,
    /// Shield vetoes over every episode; `None` with the shield off.
    #[serde(default)]
    pub vetoes: Option<u64>,
    /// Planning cycles with at least one veto, over every episode; `None`
    /// with the shield off.
    #[serde(default)]
    pub veto_cycles: Option<u64>,
    /// Share of the planning cycles with a veto (SPEC §11), a fraction:
    /// the mean over seeds of [`SeedResult::veto_cycle_share`]; `None`
    /// with the shield off.
    #[serde(default)]
    pub veto_cycle_share: Option<Estimate>,
}

impl CellSummary {
    /// The summary of `seeds`, the results of `cell`.
    #[must_use]
    pub fn of(cell: Cell, seeds: &[&SeedResult]) -> Self {
        let est =
            |f: fn(&SeedResult) -> Option<f64>| Estimate::of(seeds.iter().filter_map(|s| f(s)));
        let longest = seeds
            .iter()
            .flat_map(|s| s.episodes.iter().map(|e| e.trust.len()))
            .max()
            .unwrap_or(0);
        CellSummary {
            cell,
            seeds: seeds.len(),
            episodes: seeds.iter().map(|s| s.episodes.len()).sum(),
            crashes: seeds
                .iter()
                .flat_map(|s| &s.episodes)
                .filter(|e| e.crashed)
                .count(),
            crash_rate: est(SeedResult::crash_rate),
            off_road_rate: est(SeedResult::off_road_rate),
            success_rate: est(SeedResult::success_rate),
            total_reward: est(SeedResult::total_reward),
            progress: est(SeedResult::progress),
            progress_ref: est(SeedResult::progress_ref),
            speed: est(SeedResult::speed),
            hard_brakes: est(SeedResult::hard_brakes),
            ade: est(SeedResult::ade),
            fde: est(SeedResult::fde),
            sr: est(SeedResult::sr),
            spread: est(SeedResult::spread),
            trust: (0..longest)
                .map(|k| Estimate::of(seeds.iter().filter_map(|s| s.trust_at(k))))
                .collect(),
            at_fault_crashes: seeds
                .iter()
                .filter_map(|s| s.at_fault_crashes())
                .reduce(|a, b| a + b),
            vetoes: seeds.iter().filter_map(|s| s.vetoes()).reduce(|a, b| a + b),
            veto_cycles: seeds
                .iter()
                .filter_map(|s| s.veto_cycles())
                .reduce(|a, b| a + b),
            veto_cycle_share: est(SeedResult::veto_cycle_share),
        }
    }
}

/// An evaluation: the grid, every unit's result in grid order, and every
/// cell's summary.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Evaluation {
    /// What ran.
    pub grid: Grid,
    /// The `--llm` back-end's name.
    pub backend: String,
    /// The part of the grid this is (`None`: all of it).
    pub shard: Option<Shard>,
    /// Every unit's result, in grid order.
    pub seeds: Vec<SeedResult>,
    /// Every cell with results, in grid order.
    pub cells: Vec<CellSummary>,
}

impl Evaluation {
    /// An evaluation of `grid` from its units' results (in grid order).
    #[must_use]
    pub fn new(grid: Grid, backend: String, shard: Option<Shard>, seeds: Vec<SeedResult>) -> Self {
        let mut cells = Vec::new();
        for cell in grid.cells() {
            let of_cell: Vec<&SeedResult> = seeds.iter().filter(|s| s.cell.same(&cell)).collect();
            if !of_cell.is_empty() {
                cells.push(CellSummary::of(cell, &of_cell));
            }
        }
        Evaluation {
            grid,
            backend,
            shard,
            seeds,
            cells,
        }
    }

    /// The summary of `cell` (normalised first, so any slice finds the
    /// cells that do not depend on its axes).
    #[must_use]
    pub fn summary(&self, cell: &Cell) -> Option<&CellSummary> {
        let cell = cell.normalised(&self.grid.profiles);
        self.cells.iter().find(|c| c.cell.same(&cell))
    }

    /// The seeds' results of `cell`.
    #[must_use]
    pub fn seeds_of(&self, cell: &Cell) -> Vec<&SeedResult> {
        let cell = cell.normalised(&self.grid.profiles);
        self.seeds.iter().filter(|s| s.cell.same(&cell)).collect()
    }

    /// A per-seed figure of `cell` the summaries do not keep, as they keep
    /// theirs: the mean over seeds with its 95 % interval.
    #[must_use]
    pub fn estimate(&self, cell: &Cell, f: fn(&SeedResult) -> Option<f64>) -> Option<Estimate> {
        Estimate::of(self.seeds_of(cell).into_iter().filter_map(f))
    }
}

/// Why shards do not merge.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum MergeError {
    /// No part was given.
    Nothing,
    /// Part `k` ran another grid or back-end than part 0.
    OtherGrid(usize),
    /// Part `k` is not a shard of `N` parts as part 0 is.
    NotAShard(usize),
    /// Shard `I` came twice.
    Twice(u32),
    /// Shard `I` is missing.
    Missing(u32),
    /// A shard holds a unit that is not its own, or lacks one.
    Units(u32),
}

impl fmt::Display for MergeError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            MergeError::Nothing => f.write_str("no part to merge"),
            MergeError::OtherGrid(k) => write!(f, "part {k} ran another grid or LLM than part 0"),
            MergeError::NotAShard(k) => {
                write!(f, "part {k} is not a shard of as many parts as part 0")
            }
            MergeError::Twice(i) => write!(f, "shard {i} is given twice"),
            MergeError::Missing(i) => write!(f, "shard {i} is missing"),
            MergeError::Units(i) => write!(f, "shard {i} does not hold exactly its own units"),
        }
    }
}

impl std::error::Error for MergeError {}

/// The evaluation one run of the whole grid makes, from the evaluations of
/// its `N` shards (in any order): the same units in grid order, the same
/// summaries.
///
/// # Errors
/// When the parts are not the `N` shards of one grid and back-end, each
/// once and each with exactly its own units.
pub fn merge(parts: Vec<Evaluation>) -> Result<Evaluation, MergeError> {
    let first = parts.first().ok_or(MergeError::Nothing)?;
    let (grid, backend) = (first.grid.clone(), first.backend.clone());
    let count = first.shard.map_or(1, |s| s.count);
    let mut by_index: Vec<Option<Evaluation>> = (0..count).map(|_| None).collect();
    for (k, part) in parts.into_iter().enumerate() {
        if part.grid != grid || part.backend != backend {
            return Err(MergeError::OtherGrid(k));
        }
        let shard = part.shard.unwrap_or(Shard { index: 0, count: 1 });
        if shard.count != count {
            return Err(MergeError::NotAShard(k));
        }
        let slot = by_index
            .get_mut(shard.index as usize)
            .ok_or(MergeError::NotAShard(k))?;
        if slot.is_some() {
            return Err(MergeError::Twice(shard.index));
        }
        *slot = Some(part);
    }
    let mut parts: Vec<(Shard, std::vec::IntoIter<SeedResult>)> = Vec::new();
    for (i, part) in by_index.into_iter().enumerate() {
        let i = i as u32;
        let part = part.ok_or(MergeError::Missing(i))?;
        let shard = Shard { index: i, count };
        parts.push((shard, part.seeds.into_iter()));
    }
    let mut seeds = Vec::new();
    for (k, (cell, seed)) in grid.units().into_iter().enumerate() {
        let (shard, results) = parts
            .get_mut(k % count as usize)
            .ok_or(MergeError::Missing(0))?;
        let result = results.next().ok_or(MergeError::Units(shard.index))?;
        if !result.cell.same(&cell) || result.seed != seed {
            return Err(MergeError::Units(shard.index));
        }
        seeds.push(result);
    }
    if let Some((shard, _)) = parts.iter_mut().find(|(_, r)| r.len() > 0) {
        return Err(MergeError::Units(shard.index));
    }
    Ok(Evaluation::new(grid, backend, None, seeds))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::eval::{Environment, Method, Setting};
    use ctrail_core::observation::Scenario;

    /// An episode of `cycles` planning cycles, `veto_cycles` of them with
    /// a veto (`None`: the shield off).
    fn episode(cycles: usize, veto_cycles: Option<u32>) -> EpisodeScore {
        EpisodeScore {
            trust: vec![0.5; cycles],
            veto_cycles,
            vetoes: veto_cycles.map(|n| 2 * n),
            ..EpisodeScore::default()
        }
    }

    fn seed(seed: u32, episodes: Vec<EpisodeScore>) -> SeedResult {
        SeedResult {
            cell: Cell {
                environment: Environment::Simulated(Scenario::Highway, Setting::Seen),
                method: Method::CTrail,
                budget: Some(10),
                advice: None,
                advisor: None,
                world_model: None,
                shield: Some(true),
                aggressive: None,
            },
            seed,
            episodes,
        }
    }

    #[test]
    fn the_veto_cycle_share_is_the_seeds_cycles_with_a_veto_over_its_cycles() {
        let a = seed(0, vec![episode(8, Some(2)), episode(4, Some(4))]);
        assert_eq!(a.veto_cycles(), Some(6));
        assert_eq!(a.planning_cycles(), 12);
        assert_eq!(a.veto_cycle_share(), Some(0.5));
        // Pooled over the cycles, not the mean of the episodes' shares.
        let b = seed(1, vec![episode(10, Some(1)), episode(30, Some(0))]);
        assert_eq!(b.veto_cycle_share(), Some(1.0 / 40.0));
        // The shield off: no count and no share; no cycle: no share.
        let off = seed(2, vec![episode(8, None)]);
        assert_eq!((off.veto_cycles(), off.veto_cycle_share()), (None, None));
        let empty = seed(3, vec![episode(0, Some(0))]);
        assert_eq!(
            (empty.veto_cycles(), empty.veto_cycle_share()),
            (Some(0), None)
        );

        let cell = CellSummary::of(a.cell, &[&a, &b]);
        assert_eq!(cell.veto_cycles, Some(7));
        let share = cell
            .veto_cycle_share
            .map_or((f64::NAN, 0), |e| (e.mean, e.samples));
        assert!(
            (share.0 - (0.5 + 1.0 / 40.0) / 2.0).abs() < 1e-12,
            "{share:?}"
        );
        assert_eq!(share.1, 2);
        let cell_off = CellSummary::of(off.cell, &[&off]);
        assert_eq!(
            (cell_off.veto_cycles, cell_off.veto_cycle_share),
            (None, None)
        );
    }
}
