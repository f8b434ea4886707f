//! One episode's figures, closed loop and open loop (SPEC §9), gathered
//! as the episode runs: [`EpisodeScorer`] sees every simulator frame, step
//! and planning cycle, and [`EpisodeScorer::finish`] turns them into an
//! [`EpisodeScore`]. The simulated closed loop (`crate::episode`) and log
//! replay (`crate::replay`) score through it alike.
//!
//! Closed loop (§9.1): crash, off road, progress (the distance the ego
//! travelled, summed frame by frame) against the reference driver's over
//! the same episode, success, return, mean speed and hard brakes.
//!
//! Open loop (§9.2): each cycle's planned positions `p_{t,1..H}` against
//! the reference's `g_{t,1..H}` from the same state. Whether a cycle hits
//! depends on the `H` steps after it, and an episode that ends before
//! `t + H` cuts both trajectories to the steps it ran, so cycles are kept
//! (at most `H` points each) and scored when the episode ends.

use ctrail_core::metrics::{
    MetricsConfig, MetricsError, OpenLoop, closed_loop_success, cycle_displacement,
};
use ctrail_core::observation::VehicleObservation;
use ctrail_core::planner::Plan;
use ctrail_core::shield::ShieldReport;
use serde::{Deserialize, Serialize};

/// Longest open-loop horizon kept, policy steps (SPEC §9.2's `H` is 5).
pub const MAX_HORIZON: usize = 8;

/// A trajectory of at most [`MAX_HORIZON`] positions, m.
pub type Path = heapless::Vec<[f32; 2], MAX_HORIZON>;

/// One episode's closed- and open-loop figures (SPEC §9).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct EpisodeScore {
    /// The scene's seed (the ego's track for highD).
    pub scene: u64,
    /// Policy steps run.
    pub steps: u32,
    /// The episode ended in a collision of the ego.
    pub crashed: bool,
    /// The ego left the drivable road.
    pub off_road: bool,
    /// highway-env's `has_arrived` at the end, where the scenario has a goal
    /// (intersection); `None` elsewhere.
    pub arrived: Option<bool>,
    /// Closed-loop success (SPEC §9.1).
    pub success: bool,
    /// Distance the ego travelled, m.
    pub progress: f64,
    /// Distance the reference driver travelled over the same steps, m.
    pub progress_ref: f64,
    /// Sum of the step rewards (each in `[0, 1]`).
    #[serde(rename = "return")]
    pub total_reward: f64,
    /// Mean ego speed over the frames, m/s.
    pub speed: f64,
    /// Frames with the ego's acceleration at or below the hard-brake
    /// threshold (−5 m/s²).
    pub hard_brakes: u32,
    /// The open-loop tally of the episode's cycles (SPEC §9.2).
    pub open_loop: OpenLoop,
    /// `C_t` of each planning cycle (empty for a driver that does not plan).
    pub trust: Vec<f64>,
    /// Mean normalised entropy of the root visits from step 4 on
    /// ([`crate::behaviour::SPREAD_FROM`], where the paper's injection
    /// starts; `None` without such a cycle).
    pub spread: Option<f64>,
    /// Cycles [`EpisodeScore::spread`] is the mean of.
    pub spread_cycles: u32,
    /// Cycles planned degraded (UCB1 fallback).
    pub degraded: u32,
    /// Crashes the ego caused (0 or 1: [`crate::fault`]'s at-fault
    /// measure on the simulator's true states); `None` where it is not
    /// measured (log replay).
    pub at_fault_crashes: Option<u32>,
    /// Root actions the safety shield vetoed over the episode; `None`
    /// without the shield.
    pub vetoes: Option<u32>,
    /// Planning cycles in which the shield vetoed at least one root action
    /// (SPEC §11), at most [`EpisodeScore::planning_cycles`]; `None`
    /// without the shield.
    pub veto_cycles: Option<u32>,
}

impl EpisodeScore {
    /// Open-loop ADE over the episode's cycles, m.
    #[must_use]
    pub fn ade(&self) -> Option<f64> {
        self.open_loop.ade().ok()
    }

    /// Open-loop FDE over the episode's cycles, m.
    #[must_use]
    pub fn fde(&self) -> Option<f64> {
        self.open_loop.fde().ok()
    }

    /// Open-loop SR over the episode's cycles, as a fraction.
    #[must_use]
    pub fn sr(&self) -> Option<f64> {
        self.open_loop.sr().ok()
    }

    /// Planning cycles run: one `C_t` in [`EpisodeScore::trust`] each.
    #[must_use]
    pub fn planning_cycles(&self) -> u32 {
        u32::try_from(self.trust.len()).unwrap_or(u32::MAX)
    }

    /// The score in lines, for a command's summary: open loop, closed loop,
    /// success.
    #[must_use]
    pub fn lines(&self) -> [String; 4] {
        let m = |v: Option<f64>| v.map_or("n/a".to_owned(), |v| format!("{v:.3} m"));
        [
            format!(
                "ADE      {}  (open loop at H = 5 against the reference from each cycle's state, SPEC §9.2)",
                m(self.ade())
            ),
            format!("FDE      {}", m(self.fde())),
            format!(
                "SR       {} of {} cycles (FDE <= 2 m and no crash within H steps)",
                self.open_loop.hits, self.open_loop.cycles
            ),
            format!(
                "success  {}  (closed loop, SPEC §9.1: progress {:.1} m of the reference's {:.1} m, return {:.2}, mean speed {:.1} m/s, {} hard-brake frames)",
                if self.success { "yes" } else { "no" },
                self.progress,
                self.progress_ref,
                self.total_reward,
                self.speed,
                self.hard_brakes
            ),
        ]
    }
}

/// One planning cycle kept for scoring at the episode's end.
#[derive(Clone, Debug)]
struct Cycle {
    step: u32,
    planned: Path,
    reference: Path,
}

/// Gathers an episode's figures as it runs.
#[derive(Clone, Debug)]
pub struct EpisodeScorer {
    config: MetricsConfig,
    steps: u32,
    crashed: bool,
    off_road: bool,
    progress: f64,
    last: [f32; 2],
    total_reward: f64,
    speed_sum: f64,
    frames: u32,
    hard_brakes: u32,
    cycles: Vec<Cycle>,
    trust: Vec<f64>,
    spread: (f64, u32),
    degraded: u32,
    at_fault_crashes: Option<u32>,
    vetoes: Option<u32>,
    veto_cycles: Option<u32>,
}

impl EpisodeScorer {
    /// A scorer for an ego that starts at `start`, under `config`'s `H`,
    /// `delta`, progress share and hard-brake threshold.
    #[must_use]
    pub fn new(config: &MetricsConfig, start: [f32; 2]) -> Self {
        EpisodeScorer {
            config: *config,
            steps: 0,
            crashed: false,
            off_road: false,
            progress: 0.0,
            last: start,
            total_reward: 0.0,
            speed_sum: 0.0,
            frames: 0,
            hard_brakes: 0,
            cycles: Vec::new(),
            trust: Vec::new(),
            spread: (0.0, 0),
            degraded: 0,
            at_fault_crashes: None,
            vetoes: None,
            veto_cycles: None,
        }
    }

    /// The open-loop horizon `H` in policy steps (at most [`MAX_HORIZON`]).
    #[must_use]
    pub fn horizon(&self) -> usize {
        usize::from(self.config.horizon).min(MAX_HORIZON)
    }

    /// One simulator frame of the ego: its position, speed and
    /// acceleration.
    pub fn frame(&mut self, position: [f32; 2], speed: f32, accel: f32) {
        self.progress += distance(self.last, position);
        self.last = position;
        self.speed_sum += f64::from(speed);
        self.frames = self.frames.saturating_add(1);
        if accel <= self.config.hard_brake {
            self.hard_brakes = self.hard_brakes.saturating_add(1);
        }
    }

    /// One executed policy step: its reward, and whether the ego crashed in
    /// it or is off the road after it.
    pub fn step(&mut self, reward: f32, crashed: bool, on_road: bool) {
        self.steps = self.steps.saturating_add(1);
        self.total_reward += f64::from(reward);
        self.crashed |= crashed;
        self.off_road |= !on_road;
    }

    /// The open-loop trajectories of the cycle that plans the next step:
    /// `planned` (the plan's positions after steps 1, 2, …) and `reference`
    /// (the reference driver's from the same state), each cut to `H`.
    pub fn cycle(&mut self, planned: &[[f32; 2]], reference: &[[f32; 2]]) {
        let h = self.horizon();
        let cut = |p: &[[f32; 2]]| -> Path { p.iter().take(h).copied().collect() };
        self.cycles.push(Cycle {
            step: self.steps,
            planned: cut(planned),
            reference: cut(reference),
        });
    }

    /// What the cycle's plan says of trust and the search: `C_t`, the root
    /// visits' spread, degradation.
    pub fn plan(&mut self, plan: &Plan) {
        self.trust.push(f64::from(plan.c_t));
        if self.steps as usize >= crate::behaviour::SPREAD_FROM {
            self.spread.0 += f64::from(crate::behaviour::root_visit_spread(&plan.root));
            self.spread.1 += 1;
        }
        if plan.degraded.is_some() {
            self.degraded = self.degraded.saturating_add(1);
        }
        self.shield(plan.shield.as_ref());
    }

    /// The cycle's shield report (SPEC §11): its vetoes, and whether the
    /// cycle had one. Counted from the first plan the shield judged, so an
    /// episode without it keeps `None`.
    fn shield(&mut self, report: Option<&ShieldReport>) {
        if let Some(report) = report {
            let n = u32::try_from(report.vetoes.len()).unwrap_or(u32::MAX);
            self.vetoes = Some(self.vetoes.unwrap_or(0).saturating_add(n));
            let vetoed = u32::from(!report.vetoes.is_empty());
            self.veto_cycles = Some(self.veto_cycles.unwrap_or(0).saturating_add(vetoed));
        }
    }

    /// Whether the ego has crashed so far.
    #[must_use]
    pub fn crashed(&self) -> bool {
        self.crashed
    }

    /// The at-fault measure (issue 12, [`crate::fault`]) was taken: the
    /// episode counts one at-fault crash when the ego crashed and
    /// `ego_at_fault`, else none.
    pub fn fault(&mut self, ego_at_fault: bool) {
        self.at_fault_crashes = Some(u32::from(self.crashed && ego_at_fault));
    }

    /// The episode's score: `progress_ref` is the reference driver's
    /// progress over the same steps, `arrived` the scenario's goal test at
    /// the end (`None` where it has none).
    ///
    /// # Errors
    /// When a cycle's positions are not finite.
    pub fn finish(
        self,
        scene: u64,
        progress_ref: f64,
        arrived: Option<bool>,
    ) -> Result<EpisodeScore, MetricsError> {
        let h = self.horizon() as u32;
        let failed = self.crashed || self.off_road;
        let mut open_loop = OpenLoop::default();
        for c in &self.cycles {
            // The steps the episode ran after the cycle, at most H.
            let ran = self.steps.saturating_sub(c.step).min(h) as usize;
            let (Some(p), Some(g)) = (
                c.planned.get(..ran.min(c.planned.len())),
                c.reference.get(..ran.min(c.reference.len())),
            ) else {
                continue;
            };
            let d = match cycle_displacement(p, g) {
                Ok(d) => d,
                Err(MetricsError::Empty) => continue,
                Err(e) => return Err(e),
            };
            // A crash or leaving the road ends the episode: the cycle is
            // clean unless that end came within H steps of it.
            let clean = !(failed && self.steps <= c.step + h);
            open_loop.push(&d, clean, &self.config)?;
        }
        let progress = self.progress;
        Ok(EpisodeScore {
            scene,
            steps: self.steps,
            crashed: self.crashed,
            off_road: self.off_road,
            arrived,
            success: closed_loop_success(
                self.crashed,
                self.off_road,
                progress as f32,
                progress_ref as f32,
                arrived,
                &self.config,
            ),
            progress,
            progress_ref,
            total_reward: self.total_reward,
            speed: if self.frames == 0 {
                0.0
            } else {
                self.speed_sum / f64::from(self.frames)
            },
            hard_brakes: self.hard_brakes,
            open_loop,
            spread: (self.spread.1 > 0).then(|| self.spread.0 / f64::from(self.spread.1)),
            spread_cycles: self.spread.1,
            trust: self.trust,
            degraded: self.degraded,
            at_fault_crashes: self.at_fault_crashes,
            vetoes: self.vetoes,
            veto_cycles: self.veto_cycles,
        })
    }
}

/// Distance travelled frame by frame: [`EpisodeScorer`]'s progress for a
/// driver that is not scored itself (the reference).
#[derive(Clone, Copy, Debug)]
pub struct Odometer {
    last: [f32; 2],
    /// Distance so far, m.
    pub distance: f64,
}

impl Odometer {
    /// Starts at `start`.
    #[must_use]
    pub fn new(start: [f32; 2]) -> Self {
        Odometer {
            last: start,
            distance: 0.0,
        }
    }

    /// Moves to `position`.
    pub fn frame(&mut self, position: [f32; 2]) {
        self.distance += distance(self.last, position);
        self.last = position;
    }
}

fn distance(a: [f32; 2], b: [f32; 2]) -> f64 {
    let (dx, dy) = (f64::from(b[0] - a[0]), f64::from(b[1] - a[1]));
    (dx * dx + dy * dy).sqrt()
}

/// A mean with the half-width of its 95 % Student-t interval (SPEC §9.2:
/// tables report the mean over seeds with it).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Estimate {
    /// The mean.
    pub mean: f64,
    /// Half-width of the 95 % interval (0 for one sample).
    pub half_width: f64,
    /// Samples.
    pub samples: u32,
}

impl Estimate {
    /// The estimate of `values` (non-finite ones are not counted); `None`
    /// for none.
    #[must_use]
    pub fn of(values: impl IntoIterator<Item = f64>) -> Option<Estimate> {
        let mut m = ctrail_core::metrics::MeanInterval::new();
        for v in values {
            let _ = m.push_f64(v);
        }
        Some(Estimate {
            mean: m.mean_f64().ok()?,
            half_width: m.half_width_f64().ok()?,
            samples: m.len(),
        })
    }
}

/// The constant-velocity forecast of SPEC §9.2's baseline: `vehicle`'s
/// position after each of `steps` policy steps of `dt` seconds at its
/// current speed and heading.
#[must_use]
pub fn constant_velocity(vehicle: &VehicleObservation, steps: usize, dt: f32) -> Path {
    let (sin, cos) = vehicle.heading.sin_cos();
    (1..=steps.min(MAX_HORIZON))
        .map(|k| {
            let t = k as f32 * dt * vehicle.speed;
            [vehicle.x + t * cos, vehicle.y + t * sin]
        })
        .collect()
}

/// The positions of a plan's principal variation (SPEC §9.2's `p_{t,k}`).
#[must_use]
pub fn planned_path(plan: &Plan) -> Path {
    plan.predicted
        .iter()
        .take(MAX_HORIZON)
        .map(|s| [s.pose.x, s.pose.y])
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn straight(n: usize, speed: f32) -> Vec<[f32; 2]> {
        (1..=n).map(|k| [k as f32 * speed, 0.0]).collect()
    }

    #[test]
    fn progress_speed_and_hard_brakes_come_from_the_frames() {
        let mut s = EpisodeScorer::new(&MetricsConfig::default(), [0.0, 0.0]);
        s.frame([3.0, 4.0], 10.0, 0.0);
        s.frame([6.0, 8.0], 20.0, -6.0);
        s.step(0.5, false, true);
        let score = s.finish(7, 12.0, None).unwrap_or_default();
        assert_eq!(score.scene, 7);
        assert!((score.progress - 10.0).abs() < 1e-9);
        assert!((score.speed - 15.0).abs() < 1e-9);
        assert_eq!(score.hard_brakes, 1);
        assert!((score.total_reward - 0.5).abs() < 1e-9);
        // 10 m against the reference's 12: at least 80 %.
        assert!(score.success);
        let mut slow = EpisodeScorer::new(&MetricsConfig::default(), [0.0, 0.0]);
        slow.frame([9.0, 0.0], 9.0, 0.0);
        slow.step(0.5, false, true);
        assert!(!slow.finish(0, 12.0, None).unwrap_or_default().success);
    }

    #[test]
    fn a_crash_spoils_the_cycles_within_h_steps_before_it() {
        let mut s = EpisodeScorer::new(&MetricsConfig::default(), [0.0, 0.0]);
        for step in 0..8 {
            let path = straight(5, 20.0);
            s.cycle(&path, &path);
            s.step(1.0, step == 7, true);
        }
        let score = s.finish(0, 100.0, None).unwrap_or_default();
        // Cycles 0..=2 end before the crash at step 8; 3..=7 are within
        // H = 5 of it.
        assert_eq!(score.open_loop.cycles, 8);
        assert_eq!(score.open_loop.hits, 3);
        assert!(score.crashed && !score.success);
    }

    #[test]
    fn an_episode_that_ends_cuts_its_last_cycles() {
        let mut s = EpisodeScorer::new(&MetricsConfig::default(), [0.0, 0.0]);
        // Two steps; the plans diverge from the reference by 1 m a step.
        for _ in 0..2 {
            let planned: Vec<[f32; 2]> = (1..=5).map(|k| [0.0, k as f32]).collect();
            s.cycle(&planned, &straight(5, 0.0));
            s.step(1.0, false, true);
        }
        let score = s.finish(0, 0.0, None).unwrap_or_default();
        // Cycle 0 sees 2 steps (FDE 2 m: a hit), cycle 1 one (FDE 1 m).
        assert_eq!(score.open_loop.cycles, 2);
        assert!((score.open_loop.fde_sum - 3.0).abs() < 1e-9);
        assert!((score.open_loop.ade_sum - (1.5 + 1.0)).abs() < 1e-9);
        assert_eq!(score.open_loop.hits, 2);
    }

    /// A shield report vetoing `actions` (each for vehicle 1).
    fn report(actions: &[ctrail_core::Action], all_vetoed: bool) -> ShieldReport {
        use ctrail_core::shield::{Veto, VetoReason};
        let mut r = ShieldReport {
            vetoes: heapless::Vec::new(),
            all_vetoed,
        };
        for &action in actions {
            let pushed = r.vetoes.push(Veto {
                action,
                vehicle: 1,
                reason: VetoReason::Creates,
                check: ctrail_core::rss::RssCheck::default(),
            });
            assert!(pushed.is_ok());
        }
        r
    }

    #[test]
    fn veto_cycles_count_the_cycles_whose_shield_report_has_a_veto() {
        use ctrail_core::Action;
        let reports = [
            report(&[], false),
            report(&[Action::Faster], false),
            report(&[], false),
            report(
                &[Action::LaneLeft, Action::LaneRight, Action::Faster],
                false,
            ),
            report(
                &[
                    Action::LaneLeft,
                    Action::Idle,
                    Action::LaneRight,
                    Action::Faster,
                ],
                true,
            ),
        ];
        let mut s = EpisodeScorer::new(&MetricsConfig::default(), [0.0, 0.0]);
        for r in &reports {
            s.shield(Some(r));
        }
        let score = s.finish(0, 0.0, None).unwrap_or_default();
        let with_veto = reports.iter().filter(|r| !r.vetoes.is_empty()).count();
        assert_eq!(with_veto, 3);
        assert_eq!(score.veto_cycles, Some(3));
        // Cycles with several vetoes count once; the vetoes each.
        assert_eq!(score.vetoes, Some(1 + 3 + 4));

        // Without the shield nothing is counted, not even zero.
        let mut off = EpisodeScorer::new(&MetricsConfig::default(), [0.0, 0.0]);
        off.shield(None);
        let off = off.finish(0, 0.0, None).unwrap_or_default();
        assert_eq!((off.veto_cycles, off.vetoes), (None, None));

        // A shield that judged cycles but vetoed nothing: zero, not `None`.
        let mut calm = EpisodeScorer::new(&MetricsConfig::default(), [0.0, 0.0]);
        calm.shield(Some(&report(&[], false)));
        let calm = calm.finish(0, 0.0, None).unwrap_or_default();
        assert_eq!((calm.veto_cycles, calm.vetoes), (Some(0), Some(0)));
    }

    #[test]
    fn constant_velocity_extrapolates_along_the_heading() {
        let v = VehicleObservation {
            x: 10.0,
            y: 2.0,
            heading: core::f32::consts::FRAC_PI_2,
            speed: 4.0,
            ..VehicleObservation::default()
        };
        let p = constant_velocity(&v, 3, 0.5);
        assert_eq!(p.len(), 3);
        let last = p.last().copied().unwrap_or_default();
        assert!(
            (last[0] - 10.0).abs() < 1e-5 && (last[1] - 8.0).abs() < 1e-5,
            "{p:?}"
        );
    }
}
