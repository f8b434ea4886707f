//! Every default of SPEC in one serde-able place. Each module owns its own
//! `Config` struct; this one gathers them so the host can load a whole
//! `ctrail.toml` (missing fields take SPEC's defaults).
//!
//! SPEC §7 and §8 define two profiles. [`Config::for_profile`] gives a
//! profile's defaults; every field stays settable on its own after that.
//! Deserialising a `Config` fills missing fields from [`Config::default`]
//! (the `ctrail` profile) whatever its `profile` says: a loader that honours
//! a file's `profile` starts from [`Config::for_profile`] and lays the
//! file's keys over it (the host's config loader does).

use crate::mcts::SearchConfig;
use crate::metrics::MetricsConfig;
use crate::parse::ParseConfig;
use crate::policy::PolicyConfig;
use crate::relation::RelationConfig;
use crate::shield::ShieldConfig;
use crate::trust::TrustConfig;
use postcard::experimental::max_size::MaxSize;
use serde::{Deserialize, Serialize};

/// The rule set of SPEC §7–§8: `ctrail` (the default) or `paper` (the
/// paper's text to the letter, for reproduction and its ablation tables).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Default, Serialize, Deserialize, MaxSize)]
#[serde(rename_all = "lowercase")]
pub enum Profile {
    /// π is the mean of `alpha` with no EMA (`gamma_diri = 1`), and PUCT
    /// blends the prior toward uniform as trust falls (SPEC §7, §8).
    #[default]
    Ctrail,
    /// One Dirichlet draw per cycle, `gamma_diri = 0.3`, and PUCT's bonus
    /// scaled by `C_t` (paper Eqs. 6, 7, 14).
    Paper,
}

impl Profile {
    /// Both profiles.
    pub const ALL: [Profile; 2] = [Profile::Ctrail, Profile::Paper];

    /// The lower-case name (`ctrail`, `paper`).
    #[must_use]
    pub const fn name(self) -> &'static str {
        match self {
            Profile::Ctrail => "ctrail",
            Profile::Paper => "paper",
        }
    }

    /// Parses [`Profile::name`], any case.
    #[must_use]
    pub fn from_name(name: &str) -> Option<Profile> {
        Profile::ALL
            .into_iter()
            .find(|p| p.name().eq_ignore_ascii_case(name))
    }
}

/// All of ctrail-core's hyper-parameters, with SPEC's defaults of the
/// `ctrail` profile.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct Config {
    /// The profile these settings started from (SPEC §7–§8); the fields
    /// below are what the planner uses.
    pub profile: Profile,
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
    /// The RSS safety shield (SPEC §11).
    pub shield: ShieldConfig,
}

impl Config {
    /// SPEC's defaults of `profile`.
    #[must_use]
    pub fn for_profile(profile: Profile) -> Self {
        Config {
            profile,
            samples: 5,
            relation: RelationConfig::default(),
            parse: ParseConfig::default(),
            trust: TrustConfig::default(),
            policy: PolicyConfig::for_profile(profile),
            search: SearchConfig::for_profile(profile),
            metrics: MetricsConfig::default(),
            shield: ShieldConfig::for_profile(profile),
        }
    }
}

impl Default for Config {
    fn default() -> Self {
        Self::for_profile(Profile::Ctrail)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    use crate::mcts::select::ScoreRule;
    use crate::policy::PriorRule;

    #[test]
    fn the_defaults_are_specs() {
        let c = Config::default();
        assert_eq!(c, Config::for_profile(Profile::Ctrail));
        assert_eq!(c.samples, 5);
        assert_eq!(c.trust.alpha_llm, 0.3);
        assert_eq!((c.trust.eta, c.trust.kappa), (0.8, 20.0));
        assert_eq!(
            (c.policy.eps, c.policy.beta, c.policy.gamma_diri),
            (0.1, 1.5, 1.0)
        );
        assert_eq!(
            (c.search.simulations, c.search.depth, c.search.trust_floor),
            (50, 10, 0.05)
        );
        assert_eq!(c.metrics.delta, 2.0);
        assert!(c.shield.enabled);
        assert_eq!((c.shield.rss.rho, c.shield.rss.b_max), (0.5, 8.0));
    }

    #[test]
    fn the_profiles_differ_only_where_spec_says() {
        let (ctrail, paper) = (
            Config::for_profile(Profile::Ctrail),
            Config::for_profile(Profile::Paper),
        );
        assert_eq!(
            (ctrail.policy.prior, ctrail.search.score),
            (PriorRule::Mean, ScoreRule::TrustBlend)
        );
        assert_eq!(
            (
                paper.policy.gamma_diri,
                paper.policy.prior,
                paper.search.score
            ),
            (0.3, PriorRule::Draw, ScoreRule::Paper)
        );
        assert!(ctrail.shield.enabled && !paper.shield.enabled);
        let aligned = Config {
            profile: Profile::Ctrail,
            policy: ctrail.policy,
            search: ctrail.search,
            shield: ctrail.shield,
            ..paper
        };
        assert_eq!(aligned, ctrail, "nothing else differs");
        assert_eq!(Profile::from_name("PAPER"), Some(Profile::Paper));
        assert_eq!(Profile::from_name("spec"), None);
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
