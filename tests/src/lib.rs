//! Cross-crate tests of ctrail live in `tests/tests/`; this library only
//! locates the repository's shared folders for them.

use std::path::PathBuf;

/// The repository root (the workspace folder).
#[must_use]
pub fn repo_root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// The committed conformance fixtures.
#[must_use]
pub fn fixtures_dir() -> PathBuf {
    repo_root().join("fixtures")
}
