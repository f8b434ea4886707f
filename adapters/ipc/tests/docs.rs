//! The interface control document's two minimal clients are the files
//! that are built and run: `docs/ipc.md` must quote
//! `adapters/ipc/examples/minimal_client.rs` (compiled with the crate's
//! examples) and `adapters/python/minimal_client.py` (run against `ctrail
//! serve` by `adapters/python/tests/test_minimal.py`) word for word.
#![allow(clippy::unwrap_used, clippy::panic)]

use std::path::PathBuf;

fn read(relative: &str) -> String {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join(relative);
    std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// The first fenced block of `language` after `heading`.
fn block(doc: &str, heading: &str, language: &str) -> String {
    let after = doc
        .split_once(heading)
        .unwrap_or_else(|| panic!("no `{heading}` in docs/ipc.md"))
        .1;
    let fence = format!("```{language}\n");
    let start = after.split_once(&fence).unwrap().1;
    start.split_once("\n```").unwrap().0.to_owned() + "\n"
}

#[test]
fn the_document_quotes_the_minimal_clients_that_are_built_and_run() {
    let doc = read("../../docs/ipc.md");
    assert_eq!(
        block(&doc, "## A minimal client in Rust", "rust"),
        read("examples/minimal_client.rs"),
        "docs/ipc.md's Rust client is not adapters/ipc/examples/minimal_client.rs"
    );
    assert_eq!(
        block(&doc, "## A minimal client in Python", "python"),
        read("../python/minimal_client.py"),
        "docs/ipc.md's Python client is not adapters/python/minimal_client.py"
    );
}
