//! `ctrail bridge` on arbitrary bytes: every non-blank line gets exactly
//! one JSON answer, an `ok` or an `error`, and the stream never ends early.
#![no_main]

use ctrail_core::Config;
use ctrail_host::bridge::{MAX_LINE_BYTES, bridge};
use ctrail_host::episode::EpisodeConfig;
use ctrail_host::synthetic::{SyntheticConfig, SyntheticLlm};
use libfuzzer_sys::fuzz_target;

fn config() -> EpisodeConfig {
    let mut core = Config::default();
    core.search.simulations = 6;
    core.search.depth = 4;
    EpisodeConfig {
        core,
        ..EpisodeConfig::default()
    }
}

fuzz_target!(|data: &[u8]| {
    let mut out = Vec::new();
    let mut llm = SyntheticLlm::new(SyntheticConfig::default());
    let stats = bridge(data, &mut out, &config(), &mut llm).expect("in-memory I/O cannot fail");
    let text = String::from_utf8(out).expect("answers are UTF-8");
    let answers: Vec<&str> = text.lines().collect();
    let lines = data
        .split(|b| *b == b'\n')
        .filter(|raw| {
            let l = raw.strip_suffix(b"\r").unwrap_or(raw);
            raw.len() > MAX_LINE_BYTES
                || std::str::from_utf8(l).map_or(true, |t| !t.trim().is_empty())
        })
        .count();
    assert_eq!(answers.len(), lines, "one answer per line");
    assert_eq!(stats.answered + stats.refused, lines as u64);
    for a in answers {
        let v: serde_json::Value = serde_json::from_str(a).expect("an answer is JSON");
        assert!(v.get("ok").is_some() != v.get("error").is_some(), "{a}");
    }
});
