//! The `--config ctrail.toml` file of `ctrail run` (an annotated example is
//! `docs/ctrail.example.toml`).
//!
//! Top-level keys and tables are `ctrail_core::Config`'s (`profile`,
//! `samples`, `[relation]`, `[parse]`, `[trust]`, `[policy]`, `[search]`,
//! `[metrics]`); beside them `[synthetic]` (the offline LLM's error rates),
//! `[openai]` (the HTTP back-end) and `[episode]` (scenario, scene, steps,
//! ablations). Every field is optional; a key that nothing reads is an
//! error, so a typo is never silently ignored. Command line flags override
//! the file.
//!
//! The profile comes first (SPEC §7–§8): `--profile`, else the file's
//! `profile`, else `ctrail`. The core's keys of the file then apply over
//! `Config::for_profile(profile)`, so `profile = "paper"` with
//! `[policy] gamma_diri = 0.5` is the paper's rules with that one change.

use super::{CliError, ScenarioArg, WorldModelArg};
use ctrail_core::Config;
use ctrail_core::config::Profile;
use ctrail_host::llm::constrain::ConstrainMode;
use ctrail_host::llm::openai::OpenAiConfig;
use ctrail_host::synthetic::SyntheticConfig;
use serde::Deserialize;
use serde::de::DeserializeOwned;
use std::path::Path;

/// The `[episode]` table: what runs, where the command line does not say.
#[derive(Clone, Debug, Default, PartialEq, Deserialize)]
#[serde(default)]
pub struct EpisodeFile {
    /// `synthetic` or the base URL of an OpenAI-compatible API.
    pub llm: Option<String>,
    /// `highway`, `merge`, `roundabout` or `intersection`.
    pub scenario: Option<ScenarioArg>,
    /// The scene's and the planner's seed.
    pub seed: Option<u64>,
    /// Policy steps at most.
    pub steps: Option<u32>,
    /// LLM sampling temperature.
    pub temperature: Option<f32>,
    /// Most tokens per reply.
    pub max_tokens: Option<u32>,
    /// `simulator` or `observation`.
    pub world_model: Option<WorldModelArg>,
    /// `seen` (4 lanes, density 2) or `unseen` (5 lanes, density 3): the
    /// paper's settings, before `lanes`, `vehicles` and `density`.
    pub scene: Option<ScenePreset>,
    /// Lanes of the highway.
    pub lanes: Option<u8>,
    /// Other vehicles on the highway.
    pub vehicles: Option<u16>,
    /// highway-env's `vehicles_density`.
    pub density: Option<f32>,
    /// Share of the NPCs that cut in front of the ego (the paper's
    /// robustness test: 0.3); none when left out.
    pub aggressive: Option<f32>,
    /// The paper's ablation "without trust".
    pub without_trust: bool,
    /// The paper's ablation "without Dirichlet policy".
    pub without_dirichlet: bool,
    /// The paper's ablation "without adaptive update".
    pub without_adaptive_update: bool,
}

/// The paper's two scene settings.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ScenePreset {
    /// 4 lanes, density 2.0.
    Seen,
    /// 5 lanes, density 3.0.
    Unseen,
}

/// A whole configuration file.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct FileConfig {
    /// The core's hyper-parameters.
    pub core: Config,
    /// The offline LLM's rates.
    pub synthetic: SyntheticConfig,
    /// Whether the file set `[synthetic] seed` (else the episode's seed is used).
    pub synthetic_seed: bool,
    /// The HTTP back-end (its URL is `--llm` or `[episode] llm`; its
    /// `model` yields to `--model`).
    pub openai: OpenAiConfig,
    /// The `[episode]` table.
    pub episode: EpisodeFile,
}

impl FileConfig {
    /// No file: `profile`'s defaults everywhere.
    #[must_use]
    pub fn for_profile(profile: Profile) -> Self {
        let mut file = FileConfig {
            core: Config::for_profile(profile),
            ..FileConfig::default()
        };
        file.openai.constrain = ConstrainMode::for_profile(profile);
        file
    }
}

/// Reads and checks a configuration file; `profile` (the command line's)
/// wins over the file's own `profile` key.
///
/// # Errors
/// When the file cannot be read, is not TOML, holds a value of the wrong
/// type, or holds a key that nothing reads.
pub fn load(path: &Path, profile: Option<Profile>) -> Result<FileConfig, CliError> {
    let text = std::fs::read_to_string(path).map_err(|e| super::io_error(path, &e))?;
    parse(&text, profile).map_err(|CliError(why)| CliError(format!("{}: {why}", path.display())))
}

/// Parses the text of a configuration file (see [`load`]).
///
/// # Errors
/// As [`load`].
pub fn parse(text: &str, profile: Option<Profile>) -> Result<FileConfig, CliError> {
    let mut table: toml::Table = text
        .parse()
        .map_err(|e: toml::de::Error| CliError(e.to_string()))?;
    let file_profile = match table.remove("profile") {
        None => None,
        Some(toml::Value::String(name)) => Some(Profile::from_name(&name).ok_or_else(|| {
            CliError(format!(
                "profile: unknown profile {name:?} (ctrail or paper)"
            ))
        })?),
        Some(_) => return Err(CliError("profile: must be \"ctrail\" or \"paper\"".into())),
    };
    let profile = profile.or(file_profile).unwrap_or_default();
    let mut unknown = Vec::new();
    let synthetic_table = table.remove("synthetic");
    let synthetic_seed = synthetic_table
        .as_ref()
        .and_then(toml::Value::as_table)
        .is_some_and(|t| t.contains_key("seed"));
    let synthetic = section(synthetic_table, "synthetic", &mut unknown)?;
    let openai_table = table.remove("openai");
    let constrain_set = openai_table
        .as_ref()
        .and_then(toml::Value::as_table)
        .is_some_and(|t| t.contains_key("constrain"));
    if openai_table
        .as_ref()
        .and_then(toml::Value::as_table)
        .is_some_and(|t| t.contains_key("base_url"))
    {
        return Err(CliError(
            "[openai] base_url: give the URL as `--llm URL` or `[episode] llm = \"URL\"`".into(),
        ));
    }
    let mut openai: OpenAiConfig = section(openai_table, "openai", &mut unknown)?;
    if !constrain_set {
        openai.constrain = ConstrainMode::for_profile(profile);
    }
    let episode = section(table.remove("episode"), "episode", &mut unknown)?;
    let mut base = match toml::Value::try_from(Config::for_profile(profile)) {
        Ok(toml::Value::Table(t)) => t,
        _ => {
            return Err(CliError(
                "the core's defaults do not form a TOML table".into(),
            ));
        }
    };
    lay_over(&mut base, table);
    let mut core: Config = strict(toml::Value::Table(base), "", &mut unknown)?;
    core.profile = profile;
    if !unknown.is_empty() {
        return Err(CliError(format!(
            "unknown key{} {} (docs/ctrail.example.toml lists every key)",
            if unknown.len() == 1 { "" } else { "s" },
            unknown.join(", ")
        )));
    }
    Ok(FileConfig {
        core,
        synthetic,
        synthetic_seed,
        openai,
        episode,
    })
}

/// Lays `top`'s keys over `base`, table by table.
fn lay_over(base: &mut toml::Table, top: toml::Table) {
    for (key, value) in top {
        match (base.get_mut(&key), value) {
            (Some(toml::Value::Table(b)), toml::Value::Table(t)) => lay_over(b, t),
            (_, value) => {
                base.insert(key, value);
            }
        }
    }
}

fn section<T: DeserializeOwned + Default>(
    value: Option<toml::Value>,
    name: &str,
    unknown: &mut Vec<String>,
) -> Result<T, CliError> {
    match value {
        None => Ok(T::default()),
        Some(v @ toml::Value::Table(_)) => strict(v, &format!("{name}."), unknown),
        Some(_) => Err(CliError(format!("`{name}` must be a table ([{name}])"))),
    }
}

fn strict<T: DeserializeOwned>(
    value: toml::Value,
    prefix: &str,
    unknown: &mut Vec<String>,
) -> Result<T, CliError> {
    serde_ignored::deserialize(value, |path| unknown.push(format!("{prefix}{path}")))
        .map_err(|e: toml::de::Error| CliError(format!("{prefix}{}", e.message())))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_empty_file_is_all_defaults() {
        assert_eq!(parse("", None).unwrap(), FileConfig::default());
        assert_eq!(
            parse("", Some(Profile::Paper)).unwrap(),
            FileConfig::for_profile(Profile::Paper)
        );
    }

    #[test]
    fn the_profile_comes_first_and_the_file_lays_over_it() {
        let paper = Config::for_profile(Profile::Paper);
        let c = parse("profile = \"paper\"\n[policy]\neps = 0.2\n", None).unwrap();
        assert_eq!(c.core.profile, Profile::Paper);
        assert_eq!(c.core.policy.eps, 0.2);
        assert_eq!(c.core.policy.gamma_diri, paper.policy.gamma_diri);
        assert_eq!(c.core.search, paper.search);
        // The command line's profile wins over the file's.
        let c = parse("profile = \"paper\"\n", Some(Profile::Ctrail)).unwrap();
        assert_eq!(c.core, Config::default());
        // A key set in the file stays set under either profile.
        let c = parse("[policy]\ngamma_diri = 0.5\n", Some(Profile::Paper)).unwrap();
        assert_eq!(c.core.policy.gamma_diri, 0.5);
        assert_eq!(c.core.policy.prior, paper.policy.prior);
        assert!(parse("profile = \"spec\"\n", None).is_err());
        assert!(parse("profile = 1\n", None).is_err());
    }

    #[test]
    fn the_profile_picks_the_constraint_unless_the_file_does() {
        let paper = parse("profile = \"paper\"\n", None).unwrap();
        assert_eq!(paper.openai.constrain, ConstrainMode::Off);
        assert_eq!(
            FileConfig::for_profile(Profile::Paper).openai.constrain,
            ConstrainMode::Off
        );
        let ctrail = parse("", Some(Profile::Ctrail)).unwrap();
        assert_eq!(ctrail.openai.constrain, ConstrainMode::Auto);
        let set = parse("[openai]\nconstrain = \"grammar\"\n", Some(Profile::Paper)).unwrap();
        assert_eq!(set.openai.constrain, ConstrainMode::Grammar);
    }

    #[test]
    fn tables_map_onto_the_core_and_the_host() {
        let c = parse(
            r#"
            samples = 3
            [trust]
            eta = 0.7
            [search]
            simulations = 20
            [synthetic]
            relation_error_rate = 0.5
            inject_from = 4
            [openai]
            model = "tiny"
            cycle_deadline = 2.5
            [episode]
            llm = "http://127.0.0.1:9/v1"
            scenario = "merge"
            world_model = "observation"
            scene = "unseen"
            density = 1.5
            without_trust = true
            "#,
            None,
        )
        .unwrap();
        assert_eq!(c.core.samples, 3);
        assert_eq!(c.core.trust.eta, 0.7);
        assert_eq!(c.core.trust.kappa, Config::default().trust.kappa);
        assert_eq!(c.core.search.simulations, 20);
        assert_eq!(c.synthetic.relation_error_rate, 0.5);
        assert_eq!(c.synthetic.inject_from, Some(4));
        assert!(!c.synthetic_seed);
        assert_eq!(c.openai.model, "tiny");
        assert_eq!(c.openai.cycle_deadline.map(|d| d.as_secs_f64()), Some(2.5));
        assert_eq!(c.episode.llm.as_deref(), Some("http://127.0.0.1:9/v1"));
        assert_eq!(c.episode.scenario, Some(ScenarioArg::Merge));
        assert_eq!(c.episode.world_model, Some(WorldModelArg::Observation));
        assert_eq!(c.episode.scene, Some(ScenePreset::Unseen));
        assert_eq!(c.episode.density, Some(1.5));
        assert!(c.episode.without_trust);
    }

    #[test]
    fn typos_are_errors_with_their_path() {
        let e = parse(
            "[trust]\netaa = 0.7\n[episode]\nsteps = 3\nstep = 4\n",
            None,
        )
        .unwrap_err();
        assert!(e.0.contains("trust.etaa"), "{e}");
        assert!(e.0.contains("episode.step"), "{e}");
        assert!(parse("[openai]\nmodle = \"x\"\n", None).is_err());
        assert!(parse("[episode]\nscenario = \"moon\"\n", None).is_err());
        assert!(parse("samples = \"five\"\n", None).is_err());
        assert!(parse("synthetic = 3\n", None).is_err());
        assert!(parse("[openai]\nbase_url = \"http://x/v1\"\n", None).is_err());
    }

    #[test]
    fn a_given_synthetic_seed_is_noticed() {
        assert!(
            parse("[synthetic]\nseed = 0\n", None)
                .unwrap()
                .synthetic_seed
        );
    }

    #[test]
    fn the_documented_example_parses() {
        let text = include_str!("../../../docs/ctrail.example.toml");
        let c = parse(text, None).unwrap();
        assert_eq!(c.core, Config::default());
        assert_eq!(c.synthetic, SyntheticConfig::default());
    }
}
