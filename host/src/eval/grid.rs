//! What an evaluation runs: its axes (environments, methods, budgets,
//! advice, advisors, world models, the shield, aggressive traffic), the
//! cells they span and the units of work (a cell and a seed) that runs,
//! shards and merges count in.

use crate::episode::{EgoDriver, EpisodeConfig, WorldModelSource};
use crate::synthetic::{Advisor, EXPERT_SIMULATIONS};
use ctrail_core::Config;
use ctrail_core::config::Profile;
use ctrail_core::observation::Scenario;
use ctrail_core::planner::Ablation;
use ctrail_core::sim::setup::SceneConfig;
use serde::{Deserialize, Serialize};
use std::path::PathBuf;

/// A driver of the grid: C-TRAIL in one of its profiles, an ablation of
/// the default profile, or one of SPEC §9's baselines.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Method {
    /// Constant velocity: `IDLE` every step; the open loop extrapolates the
    /// current velocity.
    ConstantVelocity,
    /// highway-env's IDM with MOBIL driving the ego (log replay only: in
    /// simulation it is the reference).
    Idm,
    /// Plain UCB1 MCTS (SPEC §8), no LLM at all.
    Ucb1,
    /// C-TRAIL, profile `ctrail` (the default).
    #[serde(rename = "ctrail")]
    CTrail,
    /// C-TRAIL, profile `paper` (the paper to the letter).
    Paper,
    /// Trust fixed at 1 (paper: "w/o Trust"), default profile.
    WithoutTrust,
    /// UCB1 instead of the Dirichlet prior (paper: "w/o Dirichlet
    /// policy"), default profile, with the LLM still asked.
    WithoutDirichlet,
    /// Fresh trust only, no EMA (paper: "w/o Adaptive update"), default
    /// profile.
    WithoutAdaptiveUpdate,
}

impl Method {
    /// Every method, in table order.
    pub const ALL: [Method; 8] = [
        Method::ConstantVelocity,
        Method::Idm,
        Method::Ucb1,
        Method::CTrail,
        Method::Paper,
        Method::WithoutTrust,
        Method::WithoutDirichlet,
        Method::WithoutAdaptiveUpdate,
    ];

    /// The name the command line and the files use (`ctrail`, `ucb1`, …).
    #[must_use]
    pub const fn name(self) -> &'static str {
        match self {
            Method::ConstantVelocity => "constant-velocity",
            Method::Idm => "idm",
            Method::Ucb1 => "ucb1",
            Method::CTrail => "ctrail",
            Method::Paper => "paper",
            Method::WithoutTrust => "without-trust",
            Method::WithoutDirichlet => "without-dirichlet",
            Method::WithoutAdaptiveUpdate => "without-adaptive-update",
        }
    }

    /// The column title of the tables.
    #[must_use]
    pub const fn title(self) -> &'static str {
        match self {
            Method::ConstantVelocity => "Const. velocity",
            Method::Idm => "IDM/MOBIL",
            Method::Ucb1 => "UCB1 MCTS",
            Method::CTrail => "C-TRAIL",
            Method::Paper => "C-TRAIL (paper)",
            Method::WithoutTrust => "w/o Trust",
            Method::WithoutDirichlet => "w/o Dirichlet",
            Method::WithoutAdaptiveUpdate => "w/o Adaptive update",
        }
    }

    /// Parses [`Method::name`].
    #[must_use]
    pub fn from_name(name: &str) -> Option<Method> {
        Method::ALL
            .into_iter()
            .find(|m| m.name().eq_ignore_ascii_case(name))
    }

    /// Who drives the ego.
    #[must_use]
    pub const fn driver(self) -> EgoDriver {
        match self {
            Method::ConstantVelocity => EgoDriver::ConstantVelocity,
            Method::Idm => EgoDriver::Idm,
            _ => EgoDriver::Planner,
        }
    }

    /// Whether the method runs the planner (and so has a budget, a world
    /// model and a shield).
    #[must_use]
    pub const fn plans(self) -> bool {
        matches!(self.driver(), EgoDriver::Planner)
    }

    /// Whether the method asks the LLM (and so depends on the advice).
    #[must_use]
    pub const fn asks_llm(self) -> bool {
        self.plans() && !matches!(self, Method::Ucb1)
    }

    /// The profile whose configuration the method starts from: `ctrail`
    /// and `paper` their own, the ablations and plain UCB1 the grid's
    /// default profile.
    #[must_use]
    pub const fn profile(self, profiles: &Profiles) -> Profile {
        match self {
            Method::CTrail => Profile::Ctrail,
            Method::Paper => Profile::Paper,
            _ => profiles.ablations,
        }
    }

    /// Its ablation switches (plain UCB1 is the "without Dirichlet"
    /// switch with no LLM to ask).
    #[must_use]
    pub const fn ablation(self) -> Ablation {
        Ablation {
            without_trust: matches!(self, Method::WithoutTrust),
            without_dirichlet: matches!(self, Method::WithoutDirichlet | Method::Ucb1),
            without_adaptive_update: matches!(self, Method::WithoutAdaptiveUpdate),
        }
    }

    /// Whether the shield is on when the grid leaves it to the profile:
    /// `ctrail` and its ablations as the profile says, `paper` and plain
    /// UCB1 never.
    #[must_use]
    pub fn shield_by_default(self, profiles: &Profiles) -> bool {
        match self {
            Method::Paper | Method::Ucb1 => false,
            _ => profiles.shield_on(self.profile(profiles)),
        }
    }

    /// Whether the method runs in `environment`: the IDM driver only in
    /// replay (in simulation it is the reference), constant velocity not
    /// in highway-env (its runner drives ctrail's planner only).
    #[must_use]
    pub fn applies_to(self, environment: Environment) -> bool {
        match self {
            Method::Idm => environment == Environment::HighD,
            Method::ConstantVelocity => !matches!(environment, Environment::HighwayEnv(..)),
            _ => true,
        }
    }
}

/// The planner's configuration in each profile of SPEC §7 and §8, with
/// the configuration file's keys laid over each, and the profile the
/// ablations and plain UCB1 start from.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Profiles {
    /// Profile `ctrail`.
    pub ctrail: Config,
    /// Profile `paper`.
    pub paper: Config,
    /// The default profile: the ablations' and UCB1's.
    pub ablations: Profile,
}

impl Profiles {
    /// The configuration of `profile`.
    #[must_use]
    pub const fn of(&self, profile: Profile) -> Config {
        match profile {
            Profile::Ctrail => self.ctrail,
            Profile::Paper => self.paper,
        }
    }

    /// Whether `profile` turns the safety shield on (SPEC §11: `ctrail`
    /// does, `paper` does not, unless the file's `[shield]` says otherwise).
    #[must_use]
    pub const fn shield_on(&self, profile: Profile) -> bool {
        self.of(profile).shield.enabled
    }
}

impl Default for Profiles {
    /// Each profile's defaults; the ablations in `ctrail`.
    fn default() -> Self {
        Profiles {
            ctrail: Config::for_profile(Profile::Ctrail),
            paper: Config::for_profile(Profile::Paper),
            ablations: Profile::Ctrail,
        }
    }
}

/// The paper's two traffic settings.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Setting {
    /// 4 lanes, density 2.
    Seen,
    /// 5 lanes, density 3.
    Unseen,
}

impl Setting {
    /// Both.
    pub const ALL: [Setting; 2] = [Setting::Seen, Setting::Unseen];

    /// `seen` or `unseen`.
    #[must_use]
    pub const fn name(self) -> &'static str {
        match self {
            Setting::Seen => "seen",
            Setting::Unseen => "unseen",
        }
    }

    /// Its scene.
    #[must_use]
    pub const fn scene(self) -> SceneConfig {
        match self {
            Setting::Seen => SceneConfig::SEEN,
            Setting::Unseen => SceneConfig::UNSEEN,
        }
    }

    /// Whether the setting changes `scenario`'s scene. Only the highway's
    /// lanes and density are settings (`SceneConfig`); merge, roundabout
    /// and intersection are highway-env's fixed scenes, so their unseen
    /// runs would repeat the seen ones.
    #[must_use]
    pub fn applies_to(self, scenario: Scenario) -> bool {
        self == Setting::Seen || scenario == Scenario::Highway
    }
}

/// Where episodes run.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum Environment {
    /// A scenario of the compact simulator in a traffic setting; the
    /// reference is the simulator's IDM/MOBIL driver (SPEC §9).
    Simulated(Scenario, Setting),
    /// The same in the real Python highway-env, driven through
    /// `ctrail bridge` by `adapters/highway_env/drive.py`; closed loop only
    /// (its reference is highway-env's `IDMVehicle` from the same seed).
    HighwayEnv(Scenario, Setting),
    /// Log replay on a highD recording; the reference is the logged
    /// human driver.
    HighD,
}

impl Environment {
    /// `highway/seen`, `highway-env:highway/seen`, …, `highd`.
    #[must_use]
    pub fn name(self) -> String {
        match self {
            Environment::Simulated(s, setting) => format!("{}/{}", s.name(), setting.name()),
            Environment::HighwayEnv(s, setting) => {
                format!("highway-env:{}/{}", s.name(), setting.name())
            }
            Environment::HighD => "highd".to_owned(),
        }
    }

    /// The scenario it runs (highD replays a highway).
    #[must_use]
    pub const fn scenario(self) -> Scenario {
        match self {
            Environment::Simulated(s, _) | Environment::HighwayEnv(s, _) => s,
            Environment::HighD => Scenario::Highway,
        }
    }

    /// Whether the world model is a setting here: only the compact
    /// simulator can hand the search a copy of its state; highway-env and
    /// a log are always seen through observations.
    #[must_use]
    pub const fn has_world_model(self) -> bool {
        matches!(self, Environment::Simulated(..))
    }
}

/// The LLM's answers of SPEC §9's grid.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Advice {
    /// Correct relations and the advisor's action, no format errors
    /// ([`crate::behaviour::truthful`]).
    Truthful,
    /// Truthful, with the paper's 40 % relation injection from step 4
    /// ([`crate::behaviour::injected`]).
    Injected,
    /// No answer parses ([`crate::behaviour::Garbage`]).
    Garbage,
    /// The `--llm` back-end as configured (the synthetic LLM with its
    /// default error rates, or an HTTP model).
    Llm,
}

impl Advice {
    /// Every kind, in table order.
    pub const ALL: [Advice; 4] = [
        Advice::Truthful,
        Advice::Injected,
        Advice::Garbage,
        Advice::Llm,
    ];

    /// `truthful`, `injected`, `garbage`, `llm`.
    #[must_use]
    pub const fn name(self) -> &'static str {
        match self {
            Advice::Truthful => "truthful",
            Advice::Injected => "injected",
            Advice::Garbage => "garbage",
            Advice::Llm => "llm",
        }
    }

    /// Whether an advisor picks the advised action (the synthetic kinds).
    #[must_use]
    pub const fn has_advisor(self) -> bool {
        matches!(self, Advice::Truthful | Advice::Injected)
    }
}

/// Who picks the synthetic LLM's advised action.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum AdvisorKind {
    /// highway-env's human-like driver with a collision lookahead.
    Human,
    /// A UCB1 search of [`EXPERT_SIMULATIONS`] over the observed scene.
    Expert,
}

impl AdvisorKind {
    /// `human` or `expert`.
    #[must_use]
    pub const fn name(self) -> &'static str {
        match self {
            AdvisorKind::Human => "human",
            AdvisorKind::Expert => "expert",
        }
    }

    /// The synthetic LLM's advisor.
    #[must_use]
    pub const fn advisor(self) -> Advisor {
        match self {
            AdvisorKind::Human => Advisor::Human,
            AdvisorKind::Expert => Advisor::Expert {
                simulations: EXPERT_SIMULATIONS,
            },
        }
    }
}

/// The name of a world model in tables: `simulator` is the oracle
/// setting (the search sees inside the other drivers).
#[must_use]
pub const fn world_model_name(w: WorldModelSource) -> &'static str {
    match w {
        WorldModelSource::Observation => "observation",
        WorldModelSource::Simulator => "simulator (oracle)",
    }
}

/// The shield axis: on, off, or as each method's profile says.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ShieldSetting {
    /// As the method's profile says ([`Method::shield_by_default`]).
    Profile,
    /// On for every planner.
    On,
    /// Off for every planner.
    Off,
}

/// One cell of the grid. An axis the method or environment does not
/// depend on is `None` (constant velocity has no budget, plain UCB1 asks
/// no LLM, a log has no world model to choose), so such a cell runs once
/// and every slice of the tables finds it.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Cell {
    /// Where.
    pub environment: Environment,
    /// Who drives.
    pub method: Method,
    /// Simulations `K` per cycle.
    pub budget: Option<u32>,
    /// The LLM's answers.
    pub advice: Option<Advice>,
    /// Who picks the advised action.
    pub advisor: Option<AdvisorKind>,
    /// What the search simulates.
    pub world_model: Option<WorldModelSource>,
    /// Whether the safety shield is on.
    pub shield: Option<bool>,
    /// Share of aggressive NPCs (the paper's robustness test); `None`:
    /// highway-env's traffic.
    pub aggressive: Option<f32>,
}

impl Cell {
    /// The cell with every axis its method and environment do not depend
    /// on set to `None`, and the profile's shield made explicit.
    #[must_use]
    pub fn normalised(self, profiles: &Profiles) -> Cell {
        let m = self.method;
        if let Environment::HighwayEnv(..) = self.environment {
            // drive.py runs `ctrail bridge` with the planner flags given to
            // `ctrail eval`: its own LLM, budget and shield.
            return Cell {
                budget: None,
                advice: m.asks_llm().then_some(Advice::Llm),
                advisor: None,
                world_model: None,
                shield: None,
                aggressive: None,
                ..self
            };
        }
        let plans = m.plans();
        let advice = if m.asks_llm() { self.advice } else { None };
        Cell {
            environment: self.environment,
            method: m,
            budget: if plans { self.budget } else { None },
            advisor: if advice.is_some_and(Advice::has_advisor) {
                self.advisor
            } else {
                None
            },
            advice,
            world_model: if plans && self.environment.has_world_model() {
                self.world_model
            } else {
                None
            },
            shield: if plans {
                Some(self.shield.unwrap_or_else(|| m.shield_by_default(profiles)))
            } else {
                None
            },
            aggressive: match self.environment {
                Environment::Simulated(..) => self.aggressive,
                _ => None,
            },
        }
    }

    /// Whether two cells are the same, bit for bit (the aggressive share
    /// compares by its bits).
    #[must_use]
    pub fn same(&self, other: &Cell) -> bool {
        let bits = |c: &Cell| c.aggressive.map(f32::to_bits);
        Cell {
            aggressive: None,
            ..*self
        } == Cell {
            aggressive: None,
            ..*other
        } && bits(self) == bits(other)
    }
}

/// Where the highD recording comes from (the grid's record of it; the
/// recording itself is loaded by the caller).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct HighdSource {
    /// Its folder (`None`: the sample recording).
    pub dir: Option<PathBuf>,
    /// Its id.
    pub recording: u32,
}

/// The `I`-th of `N` disjoint parts of a grid's units (`0 <= I < N`): the
/// units whose index in grid order is `I` modulo `N`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Shard {
    /// `I`, from 0.
    pub index: u32,
    /// `N`.
    pub count: u32,
}

impl Shard {
    /// Parses `I/N`.
    ///
    /// # Errors
    /// When the text is not `I/N` with `0 <= I < N`.
    pub fn parse(text: &str) -> Result<Shard, String> {
        let bad = || format!("`{text}`: a shard is I/N with 0 <= I < N, e.g. 0/4");
        let (i, n) = text.split_once('/').ok_or_else(bad)?;
        let index: u32 = i.trim().parse().map_err(|_| bad())?;
        let count: u32 = n.trim().parse().map_err(|_| bad())?;
        if count == 0 || index >= count {
            return Err(bad());
        }
        Ok(Shard { index, count })
    }

    /// Whether unit `k` of the grid belongs to this shard.
    #[must_use]
    pub fn has(&self, k: usize) -> bool {
        k % self.count as usize == self.index as usize
    }
}

/// What to evaluate: the product of its axes, each cell over `seeds` seeds
/// of `episodes` episodes. The first value of each axis is the headline
/// slice the paper-shaped table shows.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Grid {
    /// Environments, in table order.
    pub environments: Vec<Environment>,
    /// Methods, in table order.
    pub methods: Vec<Method>,
    /// Budgets `K`.
    pub budgets: Vec<u32>,
    /// Advice kinds.
    pub advice: Vec<Advice>,
    /// Advisors.
    pub advisors: Vec<AdvisorKind>,
    /// World models.
    pub world_models: Vec<WorldModelSource>,
    /// Shield settings.
    pub shields: Vec<ShieldSetting>,
    /// Aggressive shares (`None`: highway-env's traffic).
    pub aggressive: Vec<Option<f32>>,
    /// The first seed.
    pub first_seed: u32,
    /// Seeds (the paper: 5).
    pub seeds: u32,
    /// Episodes per seed and cell.
    pub episodes: u32,
    /// Policy steps per episode; `None`: highway-env's own lengths
    /// ([`crate::episode::episode_steps`]) and [`REPLAY_STEPS`] for highD.
    pub steps: Option<u32>,
    /// The LLM's sampling (`samples`, temperature, tokens) and the
    /// episodes' defaults; scenario, scene, seed, driver, ablation and the
    /// core's configuration are the cell's.
    pub base: EpisodeConfig,
    /// The planner's configuration per profile.
    pub profiles: Profiles,
    /// The highD recording, when highD is in the grid.
    pub highd: Option<HighdSource>,
    /// How to run the highway-env environments (needed when there are any).
    pub highway_env: Option<super::HighwayEnvRunner>,
    /// Which of the cells the axes span run (every one, or only the
    /// goals').
    #[serde(default)]
    pub selection: super::goals::Selection,
}

/// Policy steps of a highD replay segment.
pub const REPLAY_STEPS: u32 = 10;

impl Default for Grid {
    /// `ctrail eval` without flags: the four scenarios (seen) and the
    /// sample highD recording, every method, K = 50, truthful advice from
    /// the human-like advisor, the observation world model, 3 seeds of 2
    /// episodes.
    fn default() -> Self {
        let mut environments: Vec<Environment> = Scenario::ALL
            .into_iter()
            .map(|s| Environment::Simulated(s, Setting::Seen))
            .collect();
        environments.push(Environment::HighD);
        Grid {
            environments,
            methods: Method::ALL.to_vec(),
            budgets: vec![50],
            advice: vec![Advice::Truthful],
            advisors: vec![AdvisorKind::Human],
            world_models: vec![WorldModelSource::Observation],
            shields: vec![ShieldSetting::Profile],
            aggressive: vec![None],
            first_seed: 0,
            seeds: 3,
            episodes: 2,
            steps: None,
            base: EpisodeConfig::default(),
            profiles: Profiles::default(),
            highd: Some(HighdSource {
                dir: None,
                recording: 1,
            }),
            highway_env: None,
            selection: super::goals::Selection::All,
        }
    }
}

impl Grid {
    /// The scene seed of episode `episode` of seed `seed`: `1000 s + e`, so
    /// every method meets the same scenes.
    #[must_use]
    pub fn scene_seed(seed: u32, episode: u32) -> u64 {
        1000 * u64::from(seed) + u64::from(episode)
    }

    /// The seeds, in order.
    pub fn seed_range(&self) -> std::ops::Range<u32> {
        self.first_seed..self.first_seed.saturating_add(self.seeds)
    }

    /// Policy steps of an episode in `environment`.
    #[must_use]
    pub fn steps_in(&self, environment: Environment) -> u32 {
        self.steps.unwrap_or(match environment {
            Environment::HighD => REPLAY_STEPS,
            other => crate::episode::episode_steps(other.scenario()),
        })
    }

    /// The cells, in table order (environment, method, budget, advice,
    /// advisor, world model, shield, aggressive share), each once:
    /// a cell that does not depend on an axis appears at its first value.
    #[must_use]
    pub fn cells(&self) -> Vec<Cell> {
        let mut cells: Vec<Cell> = Vec::new();
        let or_none = |v: Vec<Option<u32>>| if v.is_empty() { vec![None] } else { v };
        let budgets = or_none(self.budgets.iter().copied().map(Some).collect());
        for &environment in &self.environments {
            for &method in self.methods.iter().filter(|m| m.applies_to(environment)) {
                for &budget in &budgets {
                    for advice in options(&self.advice) {
                        for advisor in options(&self.advisors) {
                            for world_model in options(&self.world_models) {
                                for shield in options(&self.shields) {
                                    for &aggressive in &self.aggressive_or_none() {
                                        let cell = Cell {
                                            environment,
                                            method,
                                            budget,
                                            advice,
                                            advisor,
                                            world_model,
                                            shield: match shield {
                                                Some(ShieldSetting::On) => Some(true),
                                                Some(ShieldSetting::Off) => Some(false),
                                                Some(ShieldSetting::Profile) | None => None,
                                            },
                                            aggressive,
                                        }
                                        .normalised(&self.profiles);
                                        let selected = match self.selection {
                                            super::goals::Selection::All => true,
                                            super::goals::Selection::Goals => super::goals::reads(
                                                &cell,
                                                method.shield_by_default(&self.profiles),
                                            ),
                                        };
                                        if selected && !cells.iter().any(|c| c.same(&cell)) {
                                            cells.push(cell);
                                        }
                                    }
                                }
                            }
                        }
                    }
                }
            }
        }
        cells
    }

    fn aggressive_or_none(&self) -> Vec<Option<f32>> {
        if self.aggressive.is_empty() {
            vec![None]
        } else {
            self.aggressive.clone()
        }
    }

    /// The units of work, in grid order: every cell with every seed.
    #[must_use]
    pub fn units(&self) -> Vec<(Cell, u32)> {
        let seeds = self.seed_range();
        self.cells()
            .into_iter()
            .flat_map(|c| seeds.clone().map(move |s| (c, s)))
            .collect()
    }

    /// The headline slice's cell of `environment` and `method`: the first
    /// value of every other axis.
    #[must_use]
    pub fn headline(&self, environment: Environment, method: Method) -> Cell {
        Cell {
            environment,
            method,
            budget: self.budgets.first().copied(),
            advice: self.advice.first().copied(),
            advisor: self.advisors.first().copied(),
            world_model: self.world_models.first().copied(),
            shield: match self.shields.first() {
                Some(ShieldSetting::On) => Some(true),
                Some(ShieldSetting::Off) => Some(false),
                _ => None,
            },
            aggressive: self.aggressive.first().copied().flatten(),
        }
        .normalised(&self.profiles)
    }
}

/// `values` as options, `[None]` when empty.
fn options<T: Copy>(values: &[T]) -> Vec<Option<T>> {
    if values.is_empty() {
        vec![None]
    } else {
        values.iter().copied().map(Some).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_method_runs_once_over_the_axes_it_does_not_depend_on() {
        let grid = Grid {
            environments: vec![
                Environment::Simulated(Scenario::Highway, Setting::Seen),
                Environment::HighD,
            ],
            methods: vec![
                Method::ConstantVelocity,
                Method::Idm,
                Method::Ucb1,
                Method::CTrail,
            ],
            budgets: vec![10, 50],
            advice: vec![Advice::Truthful, Advice::Injected, Advice::Garbage],
            advisors: vec![AdvisorKind::Human, AdvisorKind::Expert],
            world_models: vec![WorldModelSource::Observation, WorldModelSource::Simulator],
            ..Grid::default()
        };
        let cells = grid.cells();
        let count = |env: Environment, m: Method| {
            cells
                .iter()
                .filter(|c| c.environment == env && c.method == m)
                .count()
        };
        let highway = Environment::Simulated(Scenario::Highway, Setting::Seen);
        assert_eq!(count(highway, Method::ConstantVelocity), 1);
        assert_eq!(count(highway, Method::Idm), 0);
        assert_eq!(count(Environment::HighD, Method::Idm), 1);
        // UCB1: budgets × world models; no advice, no advisor.
        assert_eq!(count(highway, Method::Ucb1), 2 * 2);
        // C-TRAIL: budgets × (truthful, injected) × advisors + garbage
        // (no advisor), × world models.
        assert_eq!(count(highway, Method::CTrail), 2 * (2 * 2 + 1) * 2);
        // A replay has no world model to choose.
        assert_eq!(count(Environment::HighD, Method::CTrail), 2 * (2 * 2 + 1));
        // The headline slice finds a cell of the grid for every method.
        for m in [Method::ConstantVelocity, Method::Ucb1, Method::CTrail] {
            let h = grid.headline(highway, m);
            assert!(cells.iter().any(|c| c.same(&h)), "{h:?}");
        }
        assert_eq!(grid.units().len(), cells.len() * 3);
    }

    #[test]
    fn shards_split_the_units_disjointly() {
        let shards: Vec<Shard> = (0..3)
            .map(|i| Shard::parse(&format!("{i}/3")).unwrap_or(Shard { index: 9, count: 9 }))
            .collect();
        for k in 0..30 {
            assert_eq!(shards.iter().filter(|s| s.has(k)).count(), 1);
        }
        assert!(Shard::parse("3/3").is_err());
        assert!(Shard::parse("0/0").is_err());
        assert!(Shard::parse("x").is_err());
    }

    #[test]
    fn methods_round_trip_their_names() {
        for m in Method::ALL {
            assert_eq!(Method::from_name(m.name()), Some(m));
            let json = serde_json::to_string(&m).unwrap_or_default();
            assert_eq!(json, format!("\"{}\"", m.name()));
        }
    }
}
