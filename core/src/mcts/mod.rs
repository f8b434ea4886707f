//! Monte Carlo tree search over the compact simulator (SPEC §8). This
//! release holds the selection rules; the fixed-arena tree arrives with the
//! planner.

pub mod select;

pub use select::{SearchConfig, SelectionRule};
