//! Monte Carlo tree search over a world model (SPEC §8, paper Algorithm 1):
//! the selection rules and the fixed-arena tree.

pub mod select;
pub mod tree;

pub use select::{FirstPlay, Rollout, SearchConfig, SelectionRule};
pub use tree::{Guidance, SearchError, SearchReport, Transition, Tree, WorldModel};
