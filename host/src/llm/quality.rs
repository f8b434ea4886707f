//! How useful one cycle's answers were: the share of replies in the asked
//! shape, and the relation prediction accuracy (RPA, SPEC §2) of their
//! pairs against the kinematic oracle, raw and after trust
//! (`docs/llm.md`, "Raw and trusted RPA").
//!
//! - **Raw RPA**: correct pairs over all valid pairs, every pair of every
//!   answer counted once (the paper's "no filtering" column).
//! - **Trusted RPA**: the same pairs, each weighted by its vehicle's
//!   per-relation trust `c_0i = gate(c_i_llm, c_i_kin)` (SPEC §5, §6.4),
//!   the paper's "dual trust (full)" filter `c_llm · c_kin` as a soft
//!   filter: a pair the planner trusts counts fully, one it distrusts
//!   hardly at all. Beware that `c_i_kin`'s lane term *is* agreement with
//!   the oracle (SPEC §6.2), so this figure leans on the oracle by
//!   construction, as the paper's does; [`CycleQuality::consensus_rpa`]
//!   weights by `c_i_llm` alone (agreement among the `M` answers), which
//!   never sees the oracle.

use ctrail_core::VehicleId;
use ctrail_core::parse::Reply;
use ctrail_core::planner::NeighbourTrust;
#[cfg(doc)]
use ctrail_core::planner::TrustReport;
use serde::Serialize;

/// Counts and weights of one or more cycles (they add up).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct CycleQuality {
    /// Answers asked for (`M` per cycle).
    pub replies: u32,
    /// Answers that came back as text and parsed.
    pub parsed: u32,
    /// Parsed with a legal action and at least one valid pair (the
    /// issue's "clean").
    pub usable: u32,
    /// Parsed with nothing dropped at all ([`Reply::is_clean`]).
    pub strictly_clean: u32,
    /// Valid pairs.
    pub pairs: u32,
    /// Valid pairs equal to the oracle.
    pub pairs_right: u32,
    /// Sum of the pairs' `c_0i`.
    pub trusted_weight: f64,
    /// Sum of the right pairs' `c_0i`.
    pub trusted_right: f64,
    /// Sum of the pairs' `c_i_llm`.
    pub consensus_weight: f64,
    /// Sum of the right pairs' `c_i_llm`.
    pub consensus_right: f64,
}

impl CycleQuality {
    /// The quality of one cycle: `answers` holds one entry per answer asked
    /// (`None` for a fault or a reply that did not parse), `neighbours` is
    /// what `recall` reported for them ([`TrustReport::neighbours`]).
    #[must_use]
    pub fn of<'a, const T: usize>(
        answers: impl IntoIterator<Item = Option<&'a Reply<T>>>,
        neighbours: &[NeighbourTrust],
    ) -> Self {
        let mut q = CycleQuality::default();
        let find = |id: VehicleId| neighbours.iter().find(|n| n.id == id);
        for answer in answers {
            q.replies += 1;
            let Some(reply) = answer else { continue };
            q.parsed += 1;
            q.usable += u32::from(reply.action.is_ok() && !reply.pairs().is_empty());
            q.strictly_clean += u32::from(reply.is_clean());
            for pair in reply.pairs() {
                let Some(n) = find(pair.vehicle) else {
                    continue;
                };
                let right = pair.relation == n.oracle;
                q.pairs += 1;
                q.pairs_right += u32::from(right);
                let (c0i, cllm) = (f64::from(n.relation_trust), f64::from(n.trust.llm));
                q.trusted_weight += c0i;
                q.consensus_weight += cllm;
                if right {
                    q.trusted_right += c0i;
                    q.consensus_right += cllm;
                }
            }
        }
        q
    }

    /// Adds another cycle's counts.
    pub fn add(&mut self, other: &CycleQuality) {
        self.replies += other.replies;
        self.parsed += other.parsed;
        self.usable += other.usable;
        self.strictly_clean += other.strictly_clean;
        self.pairs += other.pairs;
        self.pairs_right += other.pairs_right;
        self.trusted_weight += other.trusted_weight;
        self.trusted_right += other.trusted_right;
        self.consensus_weight += other.consensus_weight;
        self.consensus_right += other.consensus_right;
    }

    /// Usable replies over replies asked for.
    #[must_use]
    pub fn usable_share(&self) -> Option<f64> {
        ratio(f64::from(self.usable), f64::from(self.replies))
    }

    /// Raw RPA.
    #[must_use]
    pub fn raw_rpa(&self) -> Option<f64> {
        ratio(f64::from(self.pairs_right), f64::from(self.pairs))
    }

    /// Trusted RPA (weights `c_0i`).
    #[must_use]
    pub fn trusted_rpa(&self) -> Option<f64> {
        ratio(self.trusted_right, self.trusted_weight)
    }

    /// RPA weighted by commonsense trust `c_i_llm` alone (no oracle).
    #[must_use]
    pub fn consensus_rpa(&self) -> Option<f64> {
        ratio(self.consensus_right, self.consensus_weight)
    }
}

fn ratio(a: f64, b: f64) -> Option<f64> {
    (b > 0.0).then(|| a / b)
}

#[cfg(test)]
mod tests {
    use super::*;
    use ctrail_core::Relation;
    use ctrail_core::parse::{ParseConfig, parse_reply};
    use ctrail_core::trust::TrustPair;

    fn neighbour(id: VehicleId, oracle: Relation, c0i: f32, cllm: f32) -> NeighbourTrust {
        NeighbourTrust {
            id,
            fresh_llm: cllm,
            fresh_kin: 1.0,
            trust: TrustPair {
                llm: cllm,
                kin: 1.0,
            },
            relation_trust: c0i,
            majority: None,
            oracle,
        }
    }

    fn reply(text: &str) -> Reply {
        parse_reply(text.as_bytes(), 1, &[2, 3], &ParseConfig::default()).unwrap()
    }

    #[test]
    fn raw_counts_every_pair_and_trusted_weights_them_by_c0i() {
        let trust = [
            neighbour(2, Relation::Ahead, 0.9, 0.8),
            neighbour(3, Relation::Left, 0.1, 0.2),
        ];
        let right = reply("Action: IDLE\nRelation: [(1, 2, Ahead), (1, 3, Left)]");
        let wrong = reply("Action: IDLE\nRelation: [(1, 2, Back)]");
        let shapeless = reply("Relation: [(1, 3, Right)]");
        let q = CycleQuality::of([Some(&right), Some(&wrong), Some(&shapeless), None], &trust);
        assert_eq!(
            (q.replies, q.parsed, q.usable, q.strictly_clean),
            (4, 3, 2, 2)
        );
        assert_eq!((q.pairs, q.pairs_right), (4, 2));
        assert_eq!(q.raw_rpa(), Some(0.5));
        // Right: 2 (0.9) and 3 (0.1); wrong: 2 (0.9) and 3 (0.1).
        let trusted = q.trusted_rpa().unwrap();
        assert!((trusted - 1.0 / 2.0).abs() < 1e-6, "{trusted}");
        assert_eq!(q.usable_share(), Some(0.5));
        let mut total = q;
        total.add(&q);
        assert_eq!(total.pairs, 8);
        assert_eq!(total.raw_rpa(), q.raw_rpa());
        assert_eq!(CycleQuality::default().raw_rpa(), None);
    }

    #[test]
    fn trust_that_follows_the_oracle_lifts_trusted_above_raw() {
        let trust = [
            neighbour(2, Relation::Ahead, 0.9, 0.8),
            neighbour(3, Relation::Left, 0.05, 0.3),
        ];
        let a = reply("Action: IDLE\nRelation: [(1, 2, Ahead), (1, 3, Right)]");
        let q = CycleQuality::of([Some(&a)], &trust);
        assert_eq!(q.raw_rpa(), Some(0.5));
        assert!(q.trusted_rpa().unwrap() > 0.9);
        assert!(q.consensus_rpa().unwrap() > 0.7);
    }
}
