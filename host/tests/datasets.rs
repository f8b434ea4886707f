//! The highD and rounD loaders against the sample recordings that
//! `fixtures/datasets/make_samples.py` wrote (another program than the
//! one reading them), and against copies of them with broken rows.

// Helpers outside `#[test]` functions fail the test the same way.
#![allow(clippy::unwrap_used, clippy::indexing_slicing, clippy::panic)]

use ctrail_host::dataset::{
    self, DatasetError, DatasetKind, Layout, LoadPolicy, MAX_KEPT_ROW_ERRORS, Recording,
    RecordingFiles, Source, VehicleClass,
};
use std::f32::consts::PI;
use std::fs;
use std::path::{Path, PathBuf};

fn samples(kind: DatasetKind) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../fixtures/datasets")
        .join(kind.name())
}

fn recording_id(kind: DatasetKind) -> u32 {
    match kind {
        DatasetKind::HighD => 1,
        DatasetKind::RounD => 0,
    }
}

fn load(kind: DatasetKind, dir: &Path, policy: LoadPolicy) -> Result<Recording, DatasetError> {
    dataset::load(kind, dir, recording_id(kind), policy)
}

/// A copy of a sample recording in a folder of its own, for breaking.
fn copy(kind: DatasetKind, name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!(
        "ctrail-datasets-{}-{}-{name}",
        std::process::id(),
        kind.name()
    ));
    fs::create_dir_all(&dir).unwrap();
    for entry in fs::read_dir(samples(kind)).unwrap() {
        let entry = entry.unwrap();
        fs::copy(entry.path(), dir.join(entry.file_name())).unwrap();
    }
    dir
}

fn file(kind: DatasetKind, dir: &Path, suffix: &str) -> PathBuf {
    dir.join(format!("{:02}_{suffix}.csv", recording_id(kind)))
}

/// Rewrites line `line` (1 is the header) of a file.
fn edit_line(path: &Path, line: usize, edit: impl FnOnce(&str) -> String) {
    let text = fs::read_to_string(path).unwrap();
    let mut lines: Vec<String> = text.lines().map(str::to_owned).collect();
    let old = lines[line - 1].clone();
    lines[line - 1] = edit(&old);
    fs::write(path, lines.join("\n") + "\n").unwrap();
}

fn data_rows(path: &Path) -> usize {
    fs::read_to_string(path).unwrap().lines().count() - 1
}

fn states(r: &Recording) -> usize {
    r.tracks.iter().map(|t| t.states.len()).sum()
}

#[test]
fn a_highd_recording_loads_with_centres_headings_lanes_and_markings() {
    let dir = samples(DatasetKind::HighD);
    let r = load(DatasetKind::HighD, &dir, LoadPolicy::Strict).unwrap();
    assert_eq!((r.kind, r.id, r.location), (DatasetKind::HighD, 1, 2));
    assert_eq!(r.frame_rate, 25.0);
    assert_eq!(r.speed_limit, None, "-1 means no limit");
    assert_eq!(
        r.layout,
        Layout::Highway {
            upper: vec![8.51, 12.59, 16.43, 20.12],
            lower: vec![24.96, 28.58, 32.21, 36.17],
        }
    );
    assert_eq!(r.tracks.len(), 9);
    assert!(r.skipped.is_empty());
    assert_eq!(
        states(&r),
        data_rows(&file(DatasetKind::HighD, &dir, "tracks"))
    );

    // Track 1: upper-left corner (57.69, 29.43), box 4.62 x 1.92.
    let t1 = r.track(1).unwrap();
    assert_eq!(
        (t1.class, t1.driving_direction),
        (VehicleClass::Car, Some(2))
    );
    assert_eq!((t1.length, t1.width), (4.62, 1.92));
    let s = t1.at(0).unwrap();
    assert!(
        (s.x - 60.0).abs() < 1e-4 && (s.y - 30.39).abs() < 1e-4,
        "{s:?}"
    );
    assert_eq!((s.heading, s.speed(), s.lane_id), (0.0, 24.5, Some(7)));
    assert_eq!(t1.at(40).unwrap().frame, 40);
    assert!(t1.at(100_000).is_none());

    // Track 9 is a truck on the upper carriageway, driving towards -x.
    let t9 = r.track(9).unwrap();
    assert_eq!(
        (t9.class, t9.driving_direction),
        (VehicleClass::Truck, Some(1))
    );
    let s = t9.states[0];
    assert!((s.heading - PI).abs() < 1e-6 && s.vx < 0.0, "{s:?}");
    assert_eq!(s.lane_id, Some(2));

    // Track 5 changes lane 7 -> 8 (away from the median, towards +y).
    let lanes: Vec<i32> = r
        .track(5)
        .unwrap()
        .states
        .iter()
        .filter_map(|s| s.lane_id)
        .collect();
    assert_eq!((lanes[0], *lanes.last().unwrap()), (8, 7));
    assert_eq!(r.at_frame(0).count(), 9);
}

#[test]
fn a_round_recording_loads_with_headings_in_radians() {
    let dir = samples(DatasetKind::RounD);
    let r = load(DatasetKind::RounD, &dir, LoadPolicy::Strict).unwrap();
    assert_eq!((r.kind, r.id, r.frame_rate), (DatasetKind::RounD, 0, 25.0));
    assert_eq!(r.speed_limit, Some(13.89));
    assert_eq!(r.layout, Layout::Roundabout);
    assert_eq!(r.tracks.len(), 5);
    assert_eq!(
        states(&r),
        data_rows(&file(DatasetKind::RounD, &dir, "tracks"))
    );
    let t2 = r.track(2).unwrap();
    assert_eq!(
        (t2.class, t2.length, t2.width),
        (VehicleClass::Truck, 9.5, 2.5)
    );
    // Track 0 enters from +x, driving towards -x: heading near 180 degrees.
    let s = r.track(0).unwrap().states[0];
    assert!((s.heading - PI).abs() < 0.1, "{s:?}");
    assert!((s.speed() - 8.0).abs() < 0.05, "{s:?}");
    for t in &r.tracks {
        for s in &t.states {
            assert!(
                (s.vy.atan2(s.vx) - s.heading)
                    .rem_euclid(2.0 * PI)
                    .min((s.heading - s.vy.atan2(s.vx)).rem_euclid(2.0 * PI))
                    < 1e-3
            );
        }
    }
}

#[test]
fn broken_highd_rows_are_skipped_and_kept_with_file_line_and_column() {
    let kind = DatasetKind::HighD;
    let dir = copy(kind, "broken");
    let tracks = file(kind, &dir, "tracks");
    let rows = data_rows(&tracks);
    // Line 2 is track 1 at frame 0; line 3 its frame 1; line 4 its frame 2.
    edit_line(&tracks, 3, |l| {
        let mut fields: Vec<&str> = l.split(',').collect();
        fields[6] = "NaN"; // xVelocity
        fields.join(",")
    });
    edit_line(&tracks, 4, |l| l.replacen("2,1,", "2,x1,", 1));
    edit_line(&tracks, 5, |l| {
        l.split(',').take(10).collect::<Vec<_>>().join(",")
    });
    // A repeat of track 1's frame 0, and a track without a meta row.
    let mut text = fs::read_to_string(&tracks).unwrap();
    let first = text.lines().nth(1).unwrap().to_owned();
    text.push_str(&format!("{first}\n"));
    text.push_str(&first.replacen("0,1,", "0,77,", 1));
    text.push('\n');
    fs::write(&tracks, text).unwrap();

    let r = load(kind, &dir, LoadPolicy::SkipBrokenRows).unwrap();
    let found: Vec<(u64, Option<&str>)> = r.skipped.iter().map(|e| (e.line, e.column)).collect();
    let appended = rows as u64 + 2;
    assert_eq!(
        found,
        vec![
            (3, Some("xVelocity")),
            (4, Some("id")),
            (5, None),
            (appended, Some("frame")),
            (appended + 1, None),
        ],
        "{:#?}",
        r.skipped
    );
    assert!(r.skipped[0].why.contains("not finite"), "{}", r.skipped[0]);
    assert!(r.skipped[2].why.contains("10 fields"), "{}", r.skipped[2]);
    assert!(r.skipped[4].why.contains("track 77"), "{}", r.skipped[4]);
    assert!(
        r.skipped[0]
            .to_string()
            .contains("01_tracks.csv:3: column xVelocity")
    );
    // Every other row is there.
    assert_eq!(states(&r), rows - 3);
    assert!(r.track(1).unwrap().at(1).is_none());
    assert!(r.track(77).is_none());

    // Strict: the first broken row fails the load and says where.
    match load(kind, &dir, LoadPolicy::Strict) {
        Err(DatasetError::Row(e)) => assert_eq!((e.line, e.column), (3, Some("xVelocity"))),
        other => panic!("{other:?}"),
    }
}

#[test]
fn a_broken_round_meta_row_leaves_its_track_out_and_says_so() {
    let kind = DatasetKind::RounD;
    let dir = copy(kind, "meta");
    // Line 3 is track 1's meta row: its width is not a number.
    edit_line(&file(kind, &dir, "tracksMeta"), 3, |l| {
        l.replacen("1.80", "wide", 1)
    });
    let r = load(kind, &dir, LoadPolicy::SkipBrokenRows).unwrap();
    assert!(r.track(1).is_none());
    assert_eq!(r.tracks.len(), 4);
    let t1_rows = r
        .skipped
        .iter()
        .filter(|e| e.why.contains("track 1 has no row"))
        .count();
    assert_eq!(r.skipped[0].column, Some("width"));
    // Only the first few hundred are kept; every one is counted.
    assert_eq!(
        (r.skipped.len(), t1_rows),
        (MAX_KEPT_ROW_ERRORS, MAX_KEPT_ROW_ERRORS - 1)
    );
    let track_1_rows = fs::read_to_string(file(kind, &dir, "tracks"))
        .unwrap()
        .lines()
        .filter(|l| l.starts_with("0,1,"))
        .count();
    assert!(track_1_rows > 400, "{track_1_rows}");
    assert_eq!(r.skipped_count, track_1_rows as u64 + 1);
}

/// Issue 15, defect 4: a row with 3.4e38 in `x` and `width` passed the row
/// checks, overflowed the centre to infinity and killed a whole replay with
/// no file:line. Numbers are held to physical ranges now: the row is left
/// out, named.
#[test]
fn a_row_of_huge_finite_numbers_is_left_out_with_its_line() {
    let kind = DatasetKind::HighD;
    let dir = copy(kind, "huge");
    let tracks = file(kind, &dir, "tracks");
    edit_line(&tracks, 3, |l| {
        let mut fields: Vec<&str> = l.split(',').collect();
        fields[2] = "3.4e38"; // x
        fields[4] = "3.4e38"; // width
        fields.join(",")
    });
    let r = load(kind, &dir, LoadPolicy::SkipBrokenRows).unwrap();
    assert_eq!(r.skipped_count, 1);
    let e = &r.skipped[0];
    assert_eq!((e.line, e.column), (3, Some("x")));
    assert!(
        e.to_string()
            .ends_with("01_tracks.csv:3: column x: 340000000000000000000000000000000000000 is outside [-100000, 100000]"),
        "{e}"
    );
    for t in &r.tracks {
        assert!(t.states.iter().all(|s| s.x.is_finite() && s.x.abs() < 1e4));
    }
    // Each physical quantity has its range.
    for (column, value) in [(6, "150"), (8, "-1e4"), (5, "80")] {
        let dir = copy(kind, &format!("huge-{column}"));
        let tracks = file(kind, &dir, "tracks");
        edit_line(&tracks, 2, |l| {
            let mut fields: Vec<&str> = l.split(',').collect();
            fields[column] = value;
            fields.join(",")
        });
        let r = load(kind, &dir, LoadPolicy::SkipBrokenRows).unwrap();
        assert_eq!((r.skipped_count, r.skipped[0].line), (1, 2), "{value}");
    }
}

/// Issue 15, defect 4: 50 MB of CSV-like garbage took 427 MB, every broken
/// row kept with its error. Beyond the first few hundred they are counted.
#[test]
fn broken_rows_beyond_the_first_few_hundred_are_counted_not_kept() {
    let kind = DatasetKind::HighD;
    let dir = copy(kind, "garbage");
    let tracks = file(kind, &dir, "tracks");
    let mut text = fs::read_to_string(&tracks).unwrap();
    let garbage = 20_000;
    for k in 0..garbage {
        text.push_str(&format!("{k},garbage,{k};{k}\n"));
    }
    fs::write(&tracks, text).unwrap();
    let r = load(kind, &dir, LoadPolicy::SkipBrokenRows).unwrap();
    assert_eq!(r.skipped_count, garbage);
    assert_eq!(r.skipped.len(), MAX_KEPT_ROW_ERRORS);
    let plain = load(kind, &samples(kind), LoadPolicy::Strict).unwrap();
    assert_eq!(r.tracks, plain.tracks, "the good rows are all there");
}

/// Issue 15, defect 4: a frame rate of 1e-30 was accepted.
#[test]
fn a_frame_rate_outside_what_a_camera_records_is_refused() {
    for (rate, ok) in [
        ("1e-30", false),
        ("0.5", false),
        ("2000", false),
        ("25", true),
    ] {
        let dir = copy(DatasetKind::RounD, &format!("rate-{rate}"));
        edit_line(&file(DatasetKind::RounD, &dir, "recordingMeta"), 2, |l| {
            l.replacen(",25,", &format!(",{rate},"), 1)
        });
        match load(DatasetKind::RounD, &dir, LoadPolicy::Strict) {
            Ok(r) => assert!(ok, "{rate}: {}", r.frame_rate),
            Err(e @ DatasetError::Meta { .. }) => {
                assert!(!ok && e.to_string().contains("frameRate"), "{rate}: {e}");
            }
            Err(e) => panic!("{rate}: {e}"),
        }
    }
}

#[test]
fn a_recording_reads_from_memory_as_from_its_files() {
    let kind = DatasetKind::HighD;
    let dir = samples(kind);
    let bytes = |suffix: &str| fs::read(file(kind, &dir, suffix)).unwrap();
    let (meta, tracks_meta, tracks) =
        (bytes("recordingMeta"), bytes("tracksMeta"), bytes("tracks"));
    let files = RecordingFiles {
        recording_meta: Source::bytes("meta", &meta),
        tracks_meta: Source::bytes("tracksMeta", &tracks_meta),
        tracks: Source::bytes("tracks", &tracks),
    };
    let from_memory = dataset::read(kind, files, 1, LoadPolicy::Strict).unwrap();
    let from_files = load(kind, &dir, LoadPolicy::Strict).unwrap();
    assert_eq!(from_memory, from_files);
}

#[test]
fn missing_files_columns_and_bad_meta_are_typed_errors() {
    let kind = DatasetKind::HighD;
    match load(kind, Path::new("/nonexistent/highd"), LoadPolicy::Strict) {
        Err(DatasetError::Io { path, .. }) => assert!(path.ends_with("01_recordingMeta.csv")),
        other => panic!("{other:?}"),
    }

    let dir = copy(kind, "columns");
    edit_line(&file(kind, &dir, "tracks"), 1, |l| {
        l.replace("laneId", "lane")
    });
    match load(kind, &dir, LoadPolicy::SkipBrokenRows) {
        Err(DatasetError::MissingColumn { column, .. }) => assert_eq!(column, "laneId"),
        other => panic!("{other:?}"),
    }

    let dir = copy(kind, "markings");
    edit_line(&file(kind, &dir, "recordingMeta"), 2, |l| {
        l.replace("8.51;12.59;16.43;20.12", "20.12;8.51")
    });
    match load(kind, &dir, LoadPolicy::SkipBrokenRows) {
        Err(e @ DatasetError::Meta { .. }) => {
            assert!(e.to_string().contains("upperLaneMarkings"), "{e}");
        }
        other => panic!("{other:?}"),
    }

    let dir = copy(DatasetKind::RounD, "rate");
    edit_line(&file(DatasetKind::RounD, &dir, "recordingMeta"), 2, |l| {
        l.replacen(",25,", ",0,", 1)
    });
    match load(DatasetKind::RounD, &dir, LoadPolicy::SkipBrokenRows) {
        Err(e @ DatasetError::Meta { .. }) => assert!(e.to_string().contains("frameRate"), "{e}"),
        other => panic!("{other:?}"),
    }
}

#[test]
fn a_byte_order_mark_and_windows_line_ends_read_the_same() {
    let kind = DatasetKind::HighD;
    let dir = copy(kind, "crlf");
    for suffix in ["tracks", "tracksMeta", "recordingMeta"] {
        let path = file(kind, &dir, suffix);
        let text = fs::read_to_string(&path).unwrap();
        fs::write(&path, format!("\u{feff}{}", text.replace('\n', "\r\n"))).unwrap();
    }
    let plain = load(kind, &samples(kind), LoadPolicy::Strict).unwrap();
    let edited = load(kind, &dir, LoadPolicy::Strict).unwrap();
    assert_eq!(plain.tracks, edited.tracks);
    assert_eq!(plain.layout, edited.layout);
}
