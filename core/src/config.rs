//! Every default of SPEC in one serde-able place. Each module owns its own
//! `Config` struct; this one gathers them so the host can load a whole
//! `ctrail.toml` (missing fields take SPEC's defaults).

use crate::mcts::SearchConfig;
use crate::metrics::MetricsConfig;
use crate::parse::ParseConfig;
use crate::policy::PolicyConfig;
use crate::relation::RelationConfig;
use crate::trust::TrustConfig;
use serde::{Deserialize, Serialize};

/// All of ctrail-core's hyper-parameters, with SPEC's defaults.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct Config {
    /// Queries per cycle `M` (SPEC §3), 5.
    pub samples: u16,
    /// Relation oracle geometry (SPEC §2).
    pub relation: RelationConfig,
    /// LLM-reply parser limits.
    pub parse: ParseConfig,
    /// Trust (SPEC §3–§6).
    pub trust: TrustConfig,
    /// Dirichlet trust policy (SPEC §7).
    pub policy: PolicyConfig,
    /// Search (SPEC §8).
    pub search: SearchConfig,
    /// Metrics (SPEC §9).
    pub metrics: MetricsConfig,
}

impl Default for Config {
    fn default() -> Self {
        Config {
            samples: 5,
            relation: RelationConfig::default(),
            parse: ParseConfig::default(),
            trust: TrustConfig::default(),
            policy: PolicyConfig::default(),
            search: SearchConfig::default(),
            metrics: MetricsConfig::default(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_defaults_are_specs() {
        let c = Config::default();
        assert_eq!(c.samples, 5);
        assert_eq!(c.trust.alpha_llm, 0.3);
        assert_eq!((c.trust.eta, c.trust.kappa), (0.8, 20.0));
        assert_eq!(
            (c.policy.eps, c.policy.beta, c.policy.gamma_diri),
            (0.1, 1.5, 0.3)
        );
        assert_eq!(
            (c.search.simulations, c.search.depth, c.search.trust_floor),
            (50, 10, 0.05)
        );
        assert_eq!(c.metrics.delta, 2.0);
    }

    #[test]
    fn a_config_crosses_the_wire_without_allocation() {
        let mut buffer = [0u8; 256];
        let config = Config {
            samples: 7,
            ..Config::default()
        };
        let used = postcard::to_slice(&config, &mut buffer)
            .map(|b| b.len())
            .unwrap_or(0);
        assert!(used > 0);
        let back: Config = postcard::from_bytes(&buffer[..used]).unwrap_or_default();
        assert_eq!(back, config);
    }
}
