//! Regressions of the hostile-input issue (issue 15) through the `ctrail`
//! binary, as an attacker met them: bad lines into `ctrail bridge`, broken
//! highD copies into `ctrail replay`, broken fixtures into `ctrail conform`.
//! Each failed on the main branch before the fix (the closing note of the
//! issue lists what each did there).

// Helpers outside `#[test]` functions fail the test the same way.
#![allow(clippy::unwrap_used, clippy::indexing_slicing, clippy::panic)]

use std::fs;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};

fn ctrail() -> Command {
    Command::new(env!("CARGO_BIN_EXE_ctrail"))
}

fn repository(path: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..").join(path)
}

/// A fresh folder of this test's own.
fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("ctrail-hostile-{}-{name}", std::process::id()));
    let _ = fs::remove_dir_all(&dir);
    fs::create_dir_all(&dir).unwrap();
    dir
}

fn text(out: &Output) -> String {
    format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    )
}

/// `ctrail bridge` fed `input` on standard input.
fn bridge(input: &[u8]) -> Output {
    let mut child = ctrail()
        .arg("bridge")
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    child.stdin.take().unwrap().write_all(input).unwrap();
    child.wait_with_output().unwrap()
}

const NEGATIVE_LIMIT: &str = r#"{"observation":{"sequence":0,"time":0.0,"road":{"scenario":"Highway","lanes":4,"speed_limit":-1.0,"length":1000.0},"ego":{"id":0,"x":100.0,"y":4.0,"heading":0.0,"speed":25.0,"accel":0.0,"lane":1,"target_lane":1,"target_speed":25.0},"neighbours":[{"id":1,"x":150.0,"y":4.0,"heading":0.0,"speed":25.0,"accel":0.0,"lane":1,"target_lane":1,"target_speed":25.0}]}}"#;

/// Defects 1, 2 and 5 (reward): the bridge exited 101 on a negative speed
/// limit, 1 on a line of invalid UTF-8, and called a reward of 1e308
/// "non-finite numbers" of the observation.
#[test]
fn bridge_answers_every_bad_line_and_goes_on() {
    let good = NEGATIVE_LIMIT.replace("\"speed_limit\":-1.0", "\"speed_limit\":30.0");
    let huge_reward = good.replacen("{\"observation\"", "{\"reward\":1e308,\"observation\"", 1);
    let mut input = Vec::new();
    for line in [NEGATIVE_LIMIT, &good, &huge_reward] {
        input.extend_from_slice(line.as_bytes());
        input.push(b'\n');
    }
    input.extend_from_slice(b"\xff\xfe garbage\n");
    input.extend_from_slice(good.as_bytes());
    input.push(b'\n');
    let out = bridge(&input);
    let all = text(&out);
    assert!(out.status.success(), "{all}");
    let answers: Vec<&str> = std::str::from_utf8(&out.stdout).unwrap().lines().collect();
    assert_eq!(answers.len(), 5, "{all}");
    assert!(
        answers[0].contains("road.speed_limit is below its range"),
        "{}",
        answers[0]
    );
    assert!(answers[1].starts_with("{\"ok\""), "{}", answers[1]);
    // serde reads 1e308 into an f32 as infinity: the reward is named.
    assert!(
        answers[2].contains("reward is not finite"),
        "{}",
        answers[2]
    );
    assert!(answers[3].contains("line 4 is not UTF-8"), "{}", answers[3]);
    assert!(answers[4].starts_with("{\"ok\""), "{}", answers[4]);
    assert!(all.contains("2 answered, 3 refused"), "{all}");
}

/// A copy of the highD sample in a folder of its own, with `edit` applied
/// to the text of its tracks file.
fn highd_copy(name: &str, edit: impl FnOnce(String) -> String) -> PathBuf {
    let dir = scratch(name);
    for entry in fs::read_dir(repository("fixtures/datasets/highd")).unwrap() {
        let entry = entry.unwrap();
        fs::copy(entry.path(), dir.join(entry.file_name())).unwrap();
    }
    let tracks = dir.join("01_tracks.csv");
    let text = fs::read_to_string(&tracks).unwrap();
    fs::write(&tracks, edit(text)).unwrap();
    dir
}

fn replay(data: &Path, out: &Path) -> Output {
    ctrail()
        .args([
            "replay",
            "--segments",
            "2",
            "--steps",
            "3",
            "--samples",
            "1",
        ])
        .arg("--data")
        .arg(data)
        .arg("--out")
        .arg(out)
        .output()
        .unwrap()
}

fn edit_line(text: &str, line: usize, edit: impl Fn(&str) -> String) -> String {
    text.lines()
        .enumerate()
        .map(|(k, l)| if k + 1 == line { edit(l) } else { l.to_owned() })
        .collect::<Vec<_>>()
        .join("\n")
        + "\n"
}

/// Defect 4: a row with 3.4e38 in `x` and `width` overflowed the centre
/// and killed the whole replay with no file:line. It is left out now,
/// named, and the replay runs.
#[test]
fn replay_leaves_out_a_row_of_huge_numbers_and_runs() {
    let data = highd_copy("huge", |t| {
        edit_line(&t, 30, |l| {
            let mut f: Vec<&str> = l.split(',').collect();
            f[2] = "3.4e38";
            f[4] = "3.4e38";
            f.join(",")
        })
    });
    let out = replay(&data, &scratch("huge-out"));
    let all = text(&out);
    assert!(out.status.success(), "{all}");
    assert!(
        all.contains("1 broken rows left out, the first: ")
            && all.contains("01_tracks.csv:30: column x: "),
        "{all}"
    );
}

/// Defect 4: after an unterminated quote on line 30 the run failed with
/// only "no car … tracked long enough": the line saying why (rows left
/// out) never printed.
#[test]
fn replay_says_what_it_left_out_even_when_it_then_fails() {
    let data = highd_copy("quote", |t| {
        edit_line(&t, 30, |l| l.replacen(',', ",\"", 1))
    });
    let out = replay(&data, &scratch("quote-out"));
    let all = text(&out);
    assert!(!out.status.success(), "{all}");
    assert!(all.contains("tracked long enough"), "{all}");
    assert!(
        all.contains("broken rows left out, the first: ") && all.contains("01_tracks.csv:"),
        "{all}"
    );
}

/// Defect 5: `conform` followed a directory symlink loop (one fixture
/// counted 41 times, exit 0).
#[test]
fn conform_reads_a_folder_once_and_reports_a_symlink_loop() {
    let dir = scratch("loop");
    fs::copy(
        repository("fixtures/gate/at_threshold.json"),
        dir.join("at_threshold.json"),
    )
    .unwrap();
    std::os::unix::fs::symlink(&dir, dir.join("again")).unwrap();
    let out = ctrail().arg("conform").arg(&dir).output().unwrap();
    let all = text(&out);
    assert!(!out.status.success(), "{all}");
    let lines: Vec<&str> = all.lines().collect();
    assert_eq!(lines.len(), 2, "{all}");
    assert!(
        lines[0].contains("again") && lines[0].contains("symlink loop"),
        "{all}"
    );
    assert_eq!(lines[1], "1 passed, 1 failed");
}

/// Defect 5: `max_reply_bytes: -1` was replaced by the default in silence.
#[test]
fn conform_refuses_a_bound_that_is_no_byte_count() {
    let dir = scratch("bound");
    let fixture = fs::read_to_string(repository("fixtures/parse/reply_too_long.json")).unwrap();
    let broken = fixture.replacen("\"max_reply_bytes\": 64", "\"max_reply_bytes\": -1", 1);
    assert_ne!(broken, fixture);
    fs::write(dir.join("broken.json"), broken).unwrap();
    let out = ctrail().arg("conform").arg(&dir).output().unwrap();
    let all = text(&out);
    assert!(!out.status.success(), "{all}");
    assert!(
        all.contains("params.max_reply_bytes") && all.contains("not a byte count"),
        "{all}"
    );
    assert!(all.ends_with("0 passed, 1 failed\n"), "{all}");
}
