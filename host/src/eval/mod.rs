//! The evaluation harness (SPEC §9): the paper's results and ablation
//! tables, and the closed-loop figures the field measures planners by,
//! re-run over seeds on the compact simulator, in the real highway-env and
//! on highD log replay.
//!
//! A [`Grid`] spans environments × methods × budgets `K` × advice ×
//! advisors × world models × the safety shield × aggressive traffic; each
//! [`Cell`] runs `seeds` seeds of `episodes` episodes. Episode `e` of seed
//! `s` has scene seed `1000 s + e` (planner and synthetic LLM seeded
//! alike), so every method meets the same scenes. Methods are C-TRAIL in
//! both profiles, the default profile's three ablations, plain UCB1 MCTS
//! and SPEC §9's baselines (constant velocity; IDM/MOBIL in replay). A
//! cell does not depend on the axes its method ignores (constant velocity
//! has no budget, UCB1 asks no LLM), so it runs once and every slice of
//! the tables finds it.
//!
//! Per seed, the closed-loop figures are means over its episodes and the
//! open-loop ones over its episodes' cycles; a cell reports the mean over
//! seeds with the half-width of its 95 % Student-t interval. The units (a
//! cell and a seed) run on worker threads and land in grid order, so the
//! result does not depend on the number of workers; a [`Shard`] runs every
//! `N`-th unit, and [`merge`] puts shards back into the evaluation one run
//! would have made.
//!
//! One cell from a test or an example:
//!
//! ```no_run
//! use ctrail_host::eval::{Advice, Cell, Environment, Grid, Harness, Method, Setting};
//! use ctrail_core::observation::Scenario;
//! let grid = Grid { episodes: 20, ..Grid::default() };
//! let cell = Cell {
//!     environment: Environment::Simulated(Scenario::Highway, Setting::Seen),
//!     method: Method::CTrail,
//!     budget: Some(10),
//!     advice: Some(Advice::Injected),
//!     ..grid.headline(Environment::Simulated(Scenario::Highway, Setting::Seen), Method::CTrail)
//! };
//! let no_llm = |_: u64| Err("no --llm back-end here".to_owned());
//! let harness = Harness { grid: &grid, recording: None, llm: &no_llm };
//! let seeds = harness.run_cell(&cell, 100..105).expect("runs");
//! let crash_rates: Vec<_> = seeds.iter().map(|s| s.crash_rate()).collect();
//! ```

pub mod goals;
mod grid;
mod highway_env;
mod run;
mod summary;

pub use grid::{
    Advice, AdvisorKind, Cell, Environment, Grid, HighdSource, Method, Profiles, REPLAY_STEPS,
    Setting, Shard, ShieldSetting, world_model_name,
};
pub use highway_env::HighwayEnvRunner;
pub use run::{EvalError, Harness, LlmFactory, episodes_per_unit, evaluate};
pub use summary::{CellSummary, Evaluation, MergeError, SeedResult, merge};
