//! The conformance runner (SPEC §10): loads fixture files, runs each one
//! against `ctrail-core`, and reports every field that differs.
//!
//! A fixture passes when every field of its `expected` matches. An unknown
//! kind, a malformed file, a missing input or an `expected` field the runner
//! cannot check are failures, never skips.

mod check;
mod kinds;
mod sim_trace;

use serde_json::Value;
use std::collections::BTreeSet;
use std::fmt;
use std::path::{Path, PathBuf};

pub use check::Failure;
pub use sim_trace::trace_world;

/// The result of a run over many fixtures.
#[derive(Debug, Default)]
pub struct Report {
    /// Fixtures whose every field matched.
    pub passed: usize,
    /// Fixtures with at least one failure.
    pub failed: usize,
    /// Every failure, in file order.
    pub failures: Vec<Failure>,
    /// Fixtures run, per kind (kind name, count), in first-seen order.
    pub per_kind: Vec<(String, usize)>,
}

impl Report {
    /// Whether nothing failed.
    #[must_use]
    pub fn ok(&self) -> bool {
        self.failed == 0
    }

    fn count_kind(&mut self, kind: &str) {
        match self.per_kind.iter_mut().find(|(k, _)| k == kind) {
            Some((_, n)) => *n += 1,
            None => self.per_kind.push((kind.to_owned(), 1)),
        }
    }
}

impl fmt::Display for Report {
    /// One line per failure, then `N passed, M failed`.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        for failure in &self.failures {
            writeln!(f, "{failure}")?;
        }
        write!(f, "{} passed, {} failed", self.passed, self.failed)
    }
}

/// Runs every fixture found under `paths` (files, or folders searched
/// recursively for `*.json`, in sorted order). Each folder is read once: a
/// link to a folder already read (a symlink loop, or a second link) is not
/// followed, and is reported as a failure.
#[must_use]
pub fn run_paths<P: AsRef<Path>>(paths: &[P]) -> Report {
    let mut report = Report::default();
    let mut walk = Walk::default();
    for path in paths {
        let path = path.as_ref();
        let mut files = Vec::new();
        let collected = walk.collect(path, &mut files);
        for (link, target) in walk.repeats.drain(..) {
            report.failed += 1;
            report.failures.push(Failure::file(
                &link,
                format!(
                    "a link to {}, a folder already read: not followed (a symlink loop?)",
                    target.display()
                ),
            ));
        }
        if let Err(e) = collected {
            report.failed += 1;
            report
                .failures
                .push(Failure::file(path, format!("cannot read: {e}")));
            continue;
        }
        if files.is_empty() {
            report.failed += 1;
            report
                .failures
                .push(Failure::file(path, "no fixture (*.json) found".to_owned()));
        }
        for file in files {
            run_file(&file, &mut report);
        }
    }
    report
}

/// The folders a run has read (by canonical path) and the links found
/// back to one of them.
#[derive(Default)]
struct Walk {
    read: BTreeSet<PathBuf>,
    repeats: Vec<(PathBuf, PathBuf)>,
}

impl Walk {
    fn collect(&mut self, path: &Path, files: &mut Vec<PathBuf>) -> std::io::Result<()> {
        if !path.is_dir() {
            std::fs::metadata(path)?;
            files.push(path.to_owned());
            return Ok(());
        }
        let canonical = path.canonicalize()?;
        if !self.read.insert(canonical.clone()) {
            self.repeats.push((path.to_owned(), canonical));
            return Ok(());
        }
        let mut entries: Vec<PathBuf> = std::fs::read_dir(path)?
            .map(|e| e.map(|e| e.path()))
            .collect::<Result<_, _>>()?;
        entries.sort();
        for entry in entries {
            if entry.is_dir() {
                self.collect(&entry, files)?;
            } else if entry.extension().is_some_and(|e| e == "json") {
                files.push(entry);
            }
        }
        Ok(())
    }
}

fn run_file(file: &Path, report: &mut Report) {
    let text = match std::fs::read_to_string(file) {
        Ok(t) => t,
        Err(e) => {
            report.failed += 1;
            report
                .failures
                .push(Failure::file(file, format!("cannot read: {e}")));
            return;
        }
    };
    let value: Value = match serde_json::from_str(&text) {
        Ok(v) => v,
        Err(e) => {
            report.failed += 1;
            report
                .failures
                .push(Failure::file(file, format!("malformed JSON: {e}")));
            return;
        }
    };
    match value {
        Value::Array(items) => {
            for (i, item) in items.iter().enumerate() {
                let name = PathBuf::from(format!("{}#{i}", file.display()));
                run_fixture(&name, item, report);
            }
        }
        other => run_fixture(file, &other, report),
    }
}

/// Runs one fixture object and adds its outcome to `report`.
pub fn run_fixture(file: &Path, fixture: &Value, report: &mut Report) {
    let failures = kinds::run(file, fixture);
    let kind = fixture
        .get("kind")
        .and_then(Value::as_str)
        .unwrap_or("(no kind)");
    report.count_kind(kind);
    if failures.is_empty() {
        report.passed += 1;
    } else {
        report.failed += 1;
        report.failures.extend(failures);
    }
}
