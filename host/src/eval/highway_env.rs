//! Episodes in the real Python highway-env: `adapters/highway_env/drive.py`
//! runs one with `ctrail bridge` as its driver and writes `drive.json`,
//! scored here in the closed loop. drive.py logs one position a policy
//! step (1 Hz) and highway-env's `IDMVehicle` from the same seed beside
//! it, so progress is summed per step, and there is no open-loop score (no
//! reference from each cycle's state) and no hard-brake count.

use super::grid::{Method, Setting};
use crate::metrics::{EpisodeScore, EpisodeScorer, Odometer};
use ctrail_core::metrics::MetricsConfig;
use ctrail_core::observation::Scenario;
use serde::{Deserialize, Serialize};
use serde_json::Value;
use std::path::PathBuf;

/// How to run an episode in the real highway-env: `python` runs `script`
/// (`adapters/highway_env/drive.py`), which starts `ctrail` as its bridge
/// with `bridge_flags` (the planner's flags: LLM, samples, configuration
/// file), the cell's `--shield` and the method's ablation flag, and writes its `drive.json` under
/// `work`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct HighwayEnvRunner {
    /// The Python interpreter.
    pub python: PathBuf,
    /// `drive.py`.
    pub script: PathBuf,
    /// The `ctrail` binary the bridge runs.
    pub ctrail: PathBuf,
    /// Flags for `ctrail bridge` besides the seed and the ablation.
    pub bridge_flags: Vec<String>,
    /// A folder for the episodes' logs.
    pub work: PathBuf,
}

impl HighwayEnvRunner {
    /// One episode's closed-loop score, read from `drive.json`; `shield`
    /// is the cell's (SPEC §11).
    ///
    /// # Errors
    /// When drive.py cannot run or its log cannot be read.
    pub fn episode(
        &self,
        (scenario, setting): (Scenario, Setting),
        method: Method,
        scene: u64,
        steps: u32,
        shield: bool,
        metrics: &MetricsConfig,
    ) -> Result<EpisodeScore, String> {
        let out = self.work.join(format!(
            "{}-{}-{}-{scene}",
            scenario.name(),
            setting.name(),
            method.name()
        ));
        let mut command = std::process::Command::new(&self.python);
        command
            .arg(&self.script)
            .args(["--scenario", scenario.name(), "--setting", setting.name()])
            .args(["--seed", &scene.to_string(), "--steps", &steps.to_string()])
            .arg("--ctrail")
            .arg(&self.ctrail)
            .arg("--out")
            .arg(&out)
            .arg("--")
            .args(&self.bridge_flags)
            .args(["--shield", if shield { "on" } else { "off" }]);
        let ablation = method.ablation();
        for (on, flag) in [
            (ablation.without_trust, "--without-trust"),
            (ablation.without_dirichlet, "--without-dirichlet"),
            (
                ablation.without_adaptive_update,
                "--without-adaptive-update",
            ),
        ] {
            if on {
                command.arg(flag);
            }
        }
        let result = command
            .output()
            .map_err(|e| format!("{}: {e}", self.python.display()))?;
        if !result.status.success() {
            return Err(format!(
                "drive.py failed ({}): {}",
                result.status,
                String::from_utf8_lossy(&result.stderr).trim()
            ));
        }
        let path = out.join("drive.json");
        let text =
            std::fs::read_to_string(&path).map_err(|e| format!("{}: {e}", path.display()))?;
        let log: Value =
            serde_json::from_str(&text).map_err(|e| format!("{}: {e}", path.display()))?;
        score_drive_log(&log, scene, metrics).ok_or_else(|| format!("{}: no steps", path.display()))
    }
}

/// A point `[x, y]` of a drive.json step.
fn point(v: Option<&Value>) -> Option<[f32; 2]> {
    let p = v?.as_array()?;
    Some([p.first()?.as_f64()? as f32, p.get(1)?.as_f64()? as f32])
}

/// The closed-loop score of a `drive.json` log (`None` without steps).
fn score_drive_log(log: &Value, scene: u64, metrics: &MetricsConfig) -> Option<EpisodeScore> {
    let steps = log.get("steps")?.as_array()?;
    let first = steps.first()?;
    let start = [
        first.pointer("/observation/ego/x")?.as_f64()? as f32,
        first.pointer("/observation/ego/y")?.as_f64()? as f32,
    ];
    let mut scorer = EpisodeScorer::new(metrics, start);
    let mut reference = Odometer::new(start);
    let mut degraded = 0u32;
    for s in steps {
        let speed = s
            .pointer("/observation/ego/speed")
            .and_then(Value::as_f64)
            .unwrap_or(0.0) as f32;
        scorer.frame(point(s.get("ego"))?, speed, 0.0);
        reference.frame(point(s.get("reference"))?);
        let flag = |key: &str| s.get(key).and_then(Value::as_bool);
        scorer.step(
            s.get("reward").and_then(Value::as_f64).unwrap_or(0.0) as f32,
            flag("crashed").unwrap_or(false),
            flag("on_road").unwrap_or(true),
        );
        if s.pointer("/answer/ok/degraded")
            .is_some_and(|d| !d.is_null())
            || s.pointer("/answer/error").is_some()
        {
            degraded += 1;
        }
    }
    let mut score = scorer.finish(scene, reference.distance, None).ok()?;
    score.degraded = degraded;
    Some(score)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_drive_log_scores_its_closed_loop() {
        let log = serde_json::json!({
            "steps": [
                {"observation": {"ego": {"x": 0.0, "y": 0.0, "speed": 20.0}},
                 "ego": [20.0, 0.0], "reference": [25.0, 0.0],
                 "reward": 0.5, "crashed": false, "on_road": true,
                 "answer": {"ok": {"degraded": null}}},
                {"observation": {"ego": {"x": 20.0, "y": 0.0, "speed": 22.0}},
                 "ego": [42.0, 0.0], "reference": [50.0, 0.0],
                 "reward": 0.25, "crashed": true, "on_road": true,
                 "answer": {"error": "x"}}
            ]
        });
        let score = score_drive_log(&log, 3, &MetricsConfig::default());
        let score = score.unwrap_or_default();
        assert_eq!((score.scene, score.steps, score.degraded), (3, 2, 1));
        assert!(score.crashed && !score.success);
        assert!((score.progress - 42.0).abs() < 1e-9);
        assert!((score.progress_ref - 50.0).abs() < 1e-9);
        assert!((score.total_reward - 0.75).abs() < 1e-9);
        assert_eq!(score.open_loop.cycles, 0);
        assert!(
            score_drive_log(
                &serde_json::json!({"steps": []}),
                0,
                &MetricsConfig::default()
            )
            .is_none()
        );
    }
}
