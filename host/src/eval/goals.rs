//! Issue 11's planning-quality goals G1–G4 over an evaluation: the grid
//! that measures them (`ctrail eval --grid goals`), which of its cells they
//! read, and whether each holds.
//!
//! Every goal is read on the highway, seen setting, world model
//! `observation`, the `ctrail` profile with its shield as the profile says
//! (SPEC §11: on), against plain UCB1 MCTS at the same budget:
//!
//! - **G1** (truthful advice, human-like advisor): C-TRAIL's crash rate is
//!   at most UCB1's at K = 10, 25 and 50, strictly lower at K = 10, and its
//!   mean return at least UCB1's;
//! - **G2** (expert advisor): C-TRAIL at K = 10 crashes no more often than
//!   UCB1 at K = 50;
//! - **G3** (the paper's 40 % injection from step 4, human-like, K = 50):
//!   `C_t` at step 10 is at most two thirds of step 3, the root visits
//!   spread more than under truthful advice, the crash rate is at most
//!   UCB1's plus 2 points, and "without trust" crashes more often;
//! - **G4** (garbage): every cycle degrades, and the crash rate lies in
//!   UCB1's 95 % interval.
//!
//! The `paper` profile and C-TRAIL without its shield run beside them and
//! are reported, not tested. Rates compare as fractions of all the cell's
//! episodes; returns as means over seeds.

use super::grid::{Advice, AdvisorKind, Cell, Environment, Grid, Method, Setting, ShieldSetting};
use super::summary::{CellSummary, Evaluation};
use crate::episode::WorldModelSource;
use ctrail_core::observation::Scenario;
use serde::{Deserialize, Serialize};
use std::fmt::Write as _;

/// The budgets `K` the goals compare at.
pub const GOAL_BUDGETS: [u32; 3] = [10, 25, 50];

/// The budget of G3's and the headline's comparisons.
const FULL_BUDGET: u32 = 50;

/// The 1-based steps whose `C_t` G3 compares: the last one before the
/// injection, and step 10.
const TRUST_STEPS: (usize, usize) = (3, 10);

/// G3's allowance over UCB1's crash rate, a fraction.
const INJECTED_ALLOWANCE: f64 = 0.02;

/// Which of a grid's cells run.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Selection {
    /// Every cell the axes span.
    #[default]
    All,
    /// Only the cells [`reads`] names (the goals' grid).
    Goals,
}

/// The environment every goal is read in.
const HIGHWAY: Environment = Environment::Simulated(Scenario::Highway, Setting::Seen);

/// `ctrail eval --grid goals`: the highway (seen), UCB1, C-TRAIL in both
/// profiles and "without trust", K = 50, 10, 25, truthful, injected and
/// garbage advice, the human-like and the expert advisor, the shield as
/// the profile says and off, 10 seeds of 10 episodes; only the cells the
/// goals read run ([`Selection::Goals`]).
#[must_use]
pub fn grid(defaults: Grid) -> Grid {
    Grid {
        environments: vec![HIGHWAY],
        methods: vec![
            Method::Ucb1,
            Method::CTrail,
            Method::Paper,
            Method::WithoutTrust,
        ],
        budgets: vec![FULL_BUDGET, 10, 25],
        advice: vec![Advice::Truthful, Advice::Injected, Advice::Garbage],
        advisors: vec![AdvisorKind::Human, AdvisorKind::Expert],
        world_models: vec![WorldModelSource::Observation],
        shields: vec![ShieldSetting::Profile, ShieldSetting::Off],
        aggressive: vec![None],
        seeds: 10,
        episodes: 10,
        highd: None,
        selection: Selection::Goals,
        ..defaults
    }
}

/// Whether a goal reads `cell` (or reports it beside them): which cells
/// `--grid goals` runs. `shield_on` is the profile's shield for the
/// method (the cell's shield, once normalised, says on or off).
#[must_use]
pub fn reads(cell: &Cell, shield_on: bool) -> bool {
    if cell.environment != HIGHWAY
        || cell.aggressive.is_some()
        || cell
            .world_model
            .is_some_and(|w| w != WorldModelSource::Observation)
    {
        return false;
    }
    let Some(k) = cell.budget else {
        return false;
    };
    let profile_shield = cell.shield.is_none_or(|s| s == shield_on);
    let human = cell.advisor == Some(AdvisorKind::Human);
    match (cell.method, cell.advice) {
        (Method::Ucb1, _) => profile_shield,
        // G1 (with and without the shield), G2, G3 and G4.
        (Method::CTrail, Some(Advice::Truthful)) => {
            human || (cell.advisor == Some(AdvisorKind::Expert) && k == 10 && profile_shield)
        }
        (Method::CTrail, Some(Advice::Injected)) => human && k == FULL_BUDGET && profile_shield,
        (Method::CTrail, Some(Advice::Garbage)) => profile_shield,
        // Reported beside G1 and G3.
        (Method::Paper, Some(Advice::Truthful)) => human,
        (Method::Paper | Method::WithoutTrust, Some(Advice::Injected)) => {
            human && k == FULL_BUDGET && profile_shield
        }
        _ => false,
    }
}

/// One goal's verdict.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Verdict {
    /// `G1 K=10` and the like.
    pub goal: String,
    /// What was compared, with the figures.
    pub claim: String,
    /// Whether it holds; `None` when the evaluation lacks a cell it reads.
    pub holds: Option<bool>,
    /// Each of its clauses and whether it holds (`crashes`, `return`,
    /// `trust`, `spread`, `ablation`, `degraded`), empty when not measured.
    pub clauses: Vec<(String, bool)>,
}

impl Verdict {
    /// A verdict from its clauses: it holds when every one does.
    fn of(goal: String, claim: String, clauses: &[(&str, bool)]) -> Verdict {
        Verdict {
            goal,
            claim,
            holds: Some(clauses.iter().all(|c| c.1)),
            clauses: clauses.iter().map(|&(n, ok)| (n.to_owned(), ok)).collect(),
        }
    }

    /// Whether clause `name` holds (`None`: no such clause measured).
    #[must_use]
    pub fn clause(&self, name: &str) -> Option<bool> {
        self.clauses.iter().find(|c| c.0 == name).map(|c| c.1)
    }
}

/// The figures of one cell a goal reads.
#[derive(Clone, Copy, Debug)]
struct Figures<'a> {
    summary: &'a CellSummary,
}

impl Figures<'_> {
    fn crash_rate(&self) -> f64 {
        self.summary.crashes as f64 / self.summary.episodes.max(1) as f64
    }
    fn crashes(&self) -> String {
        format!("{}/{}", self.summary.crashes, self.summary.episodes)
    }
    fn total_reward(&self) -> f64 {
        self.summary.total_reward.map_or(f64::NAN, |e| e.mean)
    }
    fn spread(&self) -> f64 {
        self.summary.spread.map_or(f64::NAN, |e| e.mean)
    }
    fn trust_at(&self, step: usize) -> f64 {
        self.summary
            .trust
            .get(step.saturating_sub(1))
            .copied()
            .flatten()
            .map_or(f64::NAN, |e| e.mean)
    }
}

/// Finds the goals' cells in an evaluation.
struct Lookup<'a> {
    eval: &'a Evaluation,
}

impl<'a> Lookup<'a> {
    /// The cell of `method` at `k` with `advice` from `advisor`, the shield
    /// as the profile says (`shield: None`) or as given.
    fn find(
        &self,
        method: Method,
        k: u32,
        advice: Option<(Advice, Option<AdvisorKind>)>,
        shield: Option<bool>,
    ) -> Option<Figures<'a>> {
        let profiles = &self.eval.grid.profiles;
        let cell = Cell {
            environment: HIGHWAY,
            method,
            budget: Some(k),
            advice: advice.map(|a| a.0),
            advisor: advice.and_then(|a| a.1),
            world_model: Some(WorldModelSource::Observation),
            shield,
            aggressive: None,
        }
        .normalised(profiles);
        self.eval
            .cells
            .iter()
            .find(|c| c.cell.same(&cell))
            .map(|summary| Figures { summary })
    }

    fn ucb1(&self, k: u32) -> Option<Figures<'a>> {
        self.find(Method::Ucb1, k, None, None)
    }

    fn ctrail(&self, k: u32, advice: Advice, advisor: AdvisorKind) -> Option<Figures<'a>> {
        let advisor = advice.has_advisor().then_some(advisor);
        self.find(Method::CTrail, k, Some((advice, advisor)), None)
    }
}

/// Every goal's verdict over `eval`, G1 per budget first.
#[must_use]
pub fn verdicts(eval: &Evaluation) -> Vec<Verdict> {
    let at = Lookup { eval };
    let mut out = Vec::new();
    for k in GOAL_BUDGETS {
        let goal = format!("G1 K={k}");
        out.push(
            match (
                at.ctrail(k, Advice::Truthful, AdvisorKind::Human),
                at.ucb1(k),
            ) {
                (Some(c), Some(u)) => {
                    let crash_ok = if k == 10 {
                        c.crash_rate() < u.crash_rate()
                    } else {
                        c.crash_rate() <= u.crash_rate()
                    };
                    let return_ok = c.total_reward() >= u.total_reward();
                    Verdict::of(
                        goal,
                        format!(
                            "crashes {} vs UCB1 {} ({}), return {:.2} vs {:.2}",
                            c.crashes(),
                            u.crashes(),
                            if k == 10 { "fewer" } else { "at most" },
                            c.total_reward(),
                            u.total_reward()
                        ),
                        &[("crashes", crash_ok), ("return", return_ok)],
                    )
                }
                _ => missing(goal),
            },
        );
    }
    out.push(
        match (
            at.ctrail(10, Advice::Truthful, AdvisorKind::Expert),
            at.ucb1(FULL_BUDGET),
        ) {
            (Some(c), Some(u)) => Verdict::of(
                "G2".into(),
                format!(
                    "expert advisor: C-TRAIL K=10 crashes {} vs UCB1 K=50 {}",
                    c.crashes(),
                    u.crashes()
                ),
                &[("crashes", c.crash_rate() <= u.crash_rate())],
            ),
            _ => missing("G2".into()),
        },
    );
    out.push(g3(&at));
    for k in GOAL_BUDGETS {
        out.push(g4(&at, k));
    }
    out
}

fn missing(goal: String) -> Verdict {
    Verdict {
        goal,
        claim: "a cell it reads is not in this evaluation".into(),
        holds: None,
        clauses: Vec::new(),
    }
}

fn g3(at: &Lookup<'_>) -> Verdict {
    let k = FULL_BUDGET;
    let injected = at.ctrail(k, Advice::Injected, AdvisorKind::Human);
    let truthful = at.ctrail(k, Advice::Truthful, AdvisorKind::Human);
    let without_trust = at.find(
        Method::WithoutTrust,
        k,
        Some((Advice::Injected, Some(AdvisorKind::Human))),
        None,
    );
    let (Some(i), Some(t), Some(w), Some(u)) = (injected, truthful, without_trust, at.ucb1(k))
    else {
        return missing("G3".into());
    };
    let (early, late) = (i.trust_at(TRUST_STEPS.0), i.trust_at(TRUST_STEPS.1));
    let trust_ok = late <= early * 2.0 / 3.0;
    let spread_ok = i.spread() > t.spread();
    let crash_ok = i.crash_rate() <= u.crash_rate() + INJECTED_ALLOWANCE;
    let ablation_ok = w.crash_rate() > i.crash_rate();
    let mark = |ok: bool| if ok { "yes" } else { "**no**" };
    Verdict::of(
        "G3".into(),
        format!(
            "K=50, human: C_t step {} {early:.3} → step {} {late:.3} ({}); spread truthful {:.3} → injected {:.3} ({}); crashes {} vs UCB1 {} + 2 points ({}); without trust {} > {} ({})",
            TRUST_STEPS.0,
            TRUST_STEPS.1,
            mark(trust_ok),
            t.spread(),
            i.spread(),
            mark(spread_ok),
            i.crashes(),
            u.crashes(),
            mark(crash_ok),
            w.crashes(),
            i.crashes(),
            mark(ablation_ok),
        ),
        &[
            ("trust", trust_ok),
            ("spread", spread_ok),
            ("crashes", crash_ok),
            ("ablation", ablation_ok),
        ],
    )
}

fn g4(at: &Lookup<'_>, k: u32) -> Verdict {
    let goal = format!("G4 K={k}");
    let (Some(g), Some(u)) = (
        at.ctrail(k, Advice::Garbage, AdvisorKind::Human),
        at.ucb1(k),
    ) else {
        return missing(goal);
    };
    let seeds = at.eval.seeds_of(&g.summary.cell);
    let steps: u64 = seeds.iter().map(|s| s.steps()).sum();
    let degraded: u64 = seeds.iter().map(|s| s.degraded()).sum();
    let Some(band) = u.summary.crash_rate else {
        return missing(goal);
    };
    let rate = g.crash_rate();
    let inside = (band.mean - band.half_width..=band.mean + band.half_width).contains(&rate);
    Verdict::of(
        goal,
        format!(
            "{degraded}/{steps} cycles degraded; crash rate {rate:.3} vs UCB1's [{:.3}, {:.3}]",
            band.mean - band.half_width,
            band.mean + band.half_width
        ),
        &[
            ("degraded", steps > 0 && degraded == steps),
            ("crashes", inside),
        ],
    )
}

/// The goals' section of `eval.md`: a line per verdict, and a table of
/// the cells G1 compares (C-TRAIL with and without its shield, the
/// `paper` profile, UCB1). Empty when the evaluation has none of them.
#[must_use]
pub fn markdown(eval: &Evaluation) -> String {
    let verdicts = verdicts(eval);
    if verdicts.iter().all(|v| v.holds.is_none()) {
        return String::new();
    }
    let at = Lookup { eval };
    let mut md = String::from(
        "\n## Issue 11's goals\n\nHighway (seen), world model `observation`, the `ctrail` profile with its shield as the profile says, against plain UCB1 at the same budget. Crashes are counts over every episode of the cell; returns the mean over seeds.\n\n",
    );
    for v in &verdicts {
        let mark = match v.holds {
            Some(true) => "holds",
            Some(false) => "**does not hold**",
            None => "not measured",
        };
        let _ = writeln!(md, "- {}: {mark} — {}", v.goal, v.claim);
    }
    md.push_str("\nTruthful advice from the human-like advisor:\n\n| K | UCB1 crashes | C-TRAIL crashes | C-TRAIL, shield off | paper crashes | UCB1 return | C-TRAIL return | C-TRAIL, shield off | paper return |\n|---|---|---|---|---|---|---|---|---|\n");
    let human = Some((Advice::Truthful, Some(AdvisorKind::Human)));
    for k in GOAL_BUDGETS {
        let row = [
            at.ucb1(k),
            at.ctrail(k, Advice::Truthful, AdvisorKind::Human),
            at.find(Method::CTrail, k, human, Some(false)),
            at.find(Method::Paper, k, human, None),
        ];
        let crashes = row.map(|c| c.map_or("–".to_owned(), |c| c.crashes()));
        let returns =
            row.map(|c| c.map_or("–".to_owned(), |c| format!("{:.2}", c.total_reward())));
        let _ = writeln!(
            md,
            "| {k} | {} | {} |",
            crashes.join(" | "),
            returns.join(" | ")
        );
    }
    md.push_str("\nThe RSS shield (issue 12), C-TRAIL under the same advice: crashes and those the ego caused (at fault), vetoes per episode, the share of planning cycles in which the shield vetoed at least one action (SPEC §11; mean over seeds), and progress (m, mean over seeds):\n\n| K | crashes, shield on | at fault | shield off | at fault | vetoes per episode | cycles with a veto (%) | progress on | progress off |\n|---|---|---|---|---|---|---|---|---|\n");
    for k in GOAL_BUDGETS {
        let on = at.find(Method::CTrail, k, human, Some(true));
        let off = at.find(Method::CTrail, k, human, Some(false));
        let (Some(on), Some(off)) = (on, off) else {
            continue;
        };
        let fault = |f: &Figures<'_>| {
            f.summary
                .at_fault_crashes
                .map_or("–".to_owned(), |n| n.to_string())
        };
        let progress = |f: &Figures<'_>| {
            f.summary
                .progress
                .map_or("–".to_owned(), |e| format!("{:.0}", e.mean))
        };
        let per_episode = on.summary.vetoes.map_or("–".to_owned(), |n| {
            format!("{:.1}", n as f64 / on.summary.episodes.max(1) as f64)
        });
        let veto_cycles = on
            .summary
            .veto_cycle_share
            .map_or("–".to_owned(), |e| format!("{:.1}", 100.0 * e.mean));
        let _ = writeln!(
            md,
            "| {k} | {} | {} | {} | {} | {per_episode} | {veto_cycles} | {} | {} |",
            on.crashes(),
            fault(&on),
            off.crashes(),
            fault(&off),
            progress(&on),
            progress(&off)
        );
    }
    md
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_goals_grid_runs_only_what_the_goals_read() {
        let grid = grid(Grid::default());
        let cells = grid.cells();
        let count = |m: Method| cells.iter().filter(|c| c.method == m).count();
        // UCB1 at three budgets; C-TRAIL: truthful human × 3 K × shield
        // on/off, expert K=10, injected K=50, garbage × 3 K.
        assert_eq!(count(Method::Ucb1), 3);
        // Without a shield in the profile, "off" is the profile's cell.
        let shield_off_too = if Method::CTrail.shield_by_default(&grid.profiles) {
            3
        } else {
            0
        };
        assert_eq!(count(Method::CTrail), 3 + shield_off_too + 1 + 1 + 3);
        assert_eq!(count(Method::Paper), 3 + 1);
        assert_eq!(count(Method::WithoutTrust), 1);
        assert!(cells.iter().all(|c| c.environment == HIGHWAY));
    }

    #[test]
    fn an_evaluation_without_the_cells_has_no_verdict() {
        let eval = Evaluation::new(Grid::default(), "synthetic".into(), None, Vec::new());
        assert!(verdicts(&eval).iter().all(|v| v.holds.is_none()));
        assert!(markdown(&eval).is_empty());
    }
}
