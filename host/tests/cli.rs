//! The `ctrail` binary as a user runs it.

use std::process::Command;

fn ctrail() -> Command {
    Command::new(env!("CARGO_BIN_EXE_ctrail"))
}

#[test]
fn conform_passes_the_committed_fixtures() {
    let fixtures = concat!(env!("CARGO_MANIFEST_DIR"), "/../fixtures");
    let out = ctrail().args(["conform", fixtures]).output().unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{stdout}");
    let last = stdout.lines().last().unwrap_or_default();
    assert!(last.ends_with(" passed, 0 failed"), "{last}");
}

#[test]
fn conform_fails_with_a_line_per_failure() {
    let dir = std::env::temp_dir().join(format!("ctrail-cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let fixture =
        r#"{ "kind": "gate", "input": { "c_llm": 1, "c_kin": 1 }, "expected": { "c": 0.5 } }"#;
    std::fs::write(dir.join("wrong.json"), fixture).unwrap();
    let out = ctrail().arg("conform").arg(&dir).output().unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(!out.status.success());
    let lines: Vec<&str> = stdout.lines().collect();
    assert_eq!(lines.len(), 2, "{stdout}");
    assert!(
        lines[0].contains("wrong.json")
            && lines[0].contains("expected.c")
            && lines[0].contains("expected 0.5")
    );
    assert_eq!(lines[1], "0 passed, 1 failed");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn serve_refuses_an_llm_it_cannot_use_before_touching_shared_memory() {
    let prefix = format!("ctrailcli{}_", std::process::id());
    let out = ctrail()
        .args(["serve", "--llm", "ftp://nowhere", "--ipc-prefix", &prefix])
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(stderr.contains("--llm `ftp://nowhere`"), "{stderr}");
    let ours = std::fs::read_dir("/dev/shm")
        .unwrap()
        .filter_map(Result::ok)
        .filter(|e| e.file_name().to_string_lossy().starts_with(&prefix))
        .count();
    assert_eq!(ours, 0);
}
