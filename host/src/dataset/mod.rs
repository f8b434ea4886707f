//! Recordings of the levelXData drone datasets highD (German motorways)
//! and rounD (German roundabouts), read from their CSV files into one
//! shape: the recording's frame rate, speed limit and road layout, and per
//! track its class, size and one state per frame, in the dataset's own
//! coordinates. The paper evaluates on both (SPEC §9: the reference is the
//! logged human trajectory); [`crate::replay`] drives the planner through
//! them.
//!
//! A recording `NN` is three files in one folder: `NN_tracks.csv`,
//! `NN_tracksMeta.csv` and `NN_recordingMeta.csv`. A missing file or
//! column is a [`DatasetError`]. A broken row (a field that is not a finite
//! number, a wrong field count, a repeated frame, a track without its meta
//! row, a number outside its physical range) is a [`RowError`] naming
//! file, line, column and why: under [`LoadPolicy::Strict`] the first one
//! fails the load; under [`LoadPolicy::SkipBrokenRows`] (the default) the
//! row is left out and counted in [`Recording::skipped_count`], the first
//! [`MAX_KEPT_ROW_ERRORS`] of them kept in [`Recording::skipped`], so
//! nothing is dropped unseen and a file of garbage costs no more memory
//! than its good rows.
//!
//! Physical ranges of a row (the planner's, [`ctrail_core::validate`]):
//! positions within ±10⁵ m, velocities within ±100 m/s, accelerations
//! within ±[`MAX_ROW_ACCEL`], sizes in [0, [`MAX_VEHICLE_SIZE`]] m; of a recording:
//! a frame rate in [`FRAME_RATE_RANGE`] Hz and a speed limit of at most
//! 100 m/s (or none).

pub mod highd;
pub mod round;
mod table;

use ctrail_core::validate::{MAX_ABS_ACCEL, MAX_ABS_POSITION, MAX_ABS_SPEED, MAX_SPEED_LIMIT};
use serde::Serialize;
use std::collections::BTreeMap;
use std::fmt;
use std::io::Read;
use std::path::{Path, PathBuf};

/// Broken rows kept with their error; those beyond are counted only.
pub const MAX_KEPT_ROW_ERRORS: usize = 200;

/// Longest side of a road user, m (a long truck is under 25 m).
pub const MAX_VEHICLE_SIZE: f32 = 50.0;

/// Largest acceleration component a row may hold, m/s². Wider than the
/// planner's ±100 (`MAX_ABS_ACCEL`), which applies where a state becomes
/// an observation: accelerations differenced from a path over one frame
/// reach hundreds of m/s² at a kink (the rounD sample holds 210).
pub const MAX_ROW_ACCEL: f32 = 10.0 * MAX_ABS_ACCEL;

/// Frame rates a recording may have, Hz (the datasets record at 25).
pub const FRAME_RATE_RANGE: (f32, f32) = (1.0, 1000.0);

/// Which dataset a recording comes from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
pub enum DatasetKind {
    /// highD: straight motorway stretches, two carriageways.
    HighD,
    /// rounD: roundabouts.
    RounD,
}

impl DatasetKind {
    /// Both kinds.
    pub const ALL: [DatasetKind; 2] = [DatasetKind::HighD, DatasetKind::RounD];

    /// The lower-case name (`highd`, `round`).
    #[must_use]
    pub const fn name(self) -> &'static str {
        match self {
            DatasetKind::HighD => "highd",
            DatasetKind::RounD => "round",
        }
    }

    /// Parses a name in any case.
    #[must_use]
    pub fn from_name(name: &str) -> Option<DatasetKind> {
        DatasetKind::ALL
            .into_iter()
            .find(|k| k.name().eq_ignore_ascii_case(name))
    }
}

/// The road users the datasets label.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
pub enum VehicleClass {
    /// A car.
    Car,
    /// A truck.
    Truck,
    /// A van.
    Van,
    /// A bus.
    Bus,
    /// A trailer (rounD tracks trailers of their own).
    Trailer,
    /// A motorcycle.
    Motorcycle,
    /// A bicycle.
    Bicycle,
    /// A pedestrian.
    Pedestrian,
    /// A label ctrail does not know.
    Other,
}

impl VehicleClass {
    /// The class a label names, in any case (`Car`, `truck_bus`, …).
    #[must_use]
    pub fn from_label(label: &str) -> VehicleClass {
        match label.to_ascii_lowercase().as_str() {
            "car" => VehicleClass::Car,
            "truck" | "truck_bus" => VehicleClass::Truck,
            "van" => VehicleClass::Van,
            "bus" => VehicleClass::Bus,
            "trailer" => VehicleClass::Trailer,
            "motorcycle" => VehicleClass::Motorcycle,
            "bicycle" => VehicleClass::Bicycle,
            "pedestrian" => VehicleClass::Pedestrian,
            _ => VehicleClass::Other,
        }
    }

    /// Whether it is a motor vehicle on the carriageway (what the planner
    /// sees as a neighbour; pedestrians and bicycles are not).
    #[must_use]
    pub const fn is_motor_vehicle(self) -> bool {
        matches!(
            self,
            VehicleClass::Car
                | VehicleClass::Truck
                | VehicleClass::Van
                | VehicleClass::Bus
                | VehicleClass::Trailer
                | VehicleClass::Motorcycle
        )
    }
}

/// One track at one frame, in the dataset's coordinates (m, m/s, m/s²).
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct TrackState {
    /// The frame.
    pub frame: u32,
    /// Centre, x.
    pub x: f32,
    /// Centre, y (highD: image-aligned, growing downwards; rounD: up).
    pub y: f32,
    /// Heading, rad, from +x towards +y (highD has none: the direction of
    /// its velocity, or of travel when standing).
    pub heading: f32,
    /// Velocity, x.
    pub vx: f32,
    /// Velocity, y.
    pub vy: f32,
    /// Acceleration, x.
    pub ax: f32,
    /// Acceleration, y.
    pub ay: f32,
    /// highD's `laneId` (rounD has no lanes).
    pub lane_id: Option<i32>,
}

impl TrackState {
    /// Speed, m/s.
    #[must_use]
    pub fn speed(&self) -> f32 {
        self.vx.hypot(self.vy)
    }

    /// Acceleration along the heading, m/s².
    #[must_use]
    pub fn longitudinal_accel(&self) -> f32 {
        let (s, c) = self.heading.sin_cos();
        self.ax * c + self.ay * s
    }
}

/// One road user's track.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Track {
    /// Its id in the recording.
    pub id: u32,
    /// What it is.
    pub class: VehicleClass,
    /// Length, m.
    pub length: f32,
    /// Width, m.
    pub width: f32,
    /// highD's `drivingDirection`: 1 drives towards −x (upper carriageway),
    /// 2 towards +x (lower). rounD has none.
    pub driving_direction: Option<u8>,
    /// Its states, one per frame, in frame order.
    pub states: Vec<TrackState>,
}

impl Track {
    /// Its state at `frame`, if it was tracked then.
    #[must_use]
    pub fn at(&self, frame: u32) -> Option<&TrackState> {
        // Frames are contiguous in the datasets; a gap falls back to search.
        let first = self.states.first()?.frame;
        let direct = frame
            .checked_sub(first)
            .and_then(|k| self.states.get(k as usize))
            .filter(|s| s.frame == frame);
        direct.or_else(|| {
            self.states
                .binary_search_by_key(&frame, |s| s.frame)
                .ok()
                .and_then(|k| self.states.get(k))
        })
    }

    /// Its first and last frame.
    #[must_use]
    pub fn frames(&self) -> Option<(u32, u32)> {
        Some((self.states.first()?.frame, self.states.last()?.frame))
    }
}

/// The road a recording shows.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub enum Layout {
    /// highD: the y of each lane marking, top to bottom, of the upper
    /// carriageway (driving towards −x) and of the lower one (towards +x).
    Highway {
        /// `upperLaneMarkings`.
        upper: Vec<f32>,
        /// `lowerLaneMarkings`.
        lower: Vec<f32>,
    },
    /// rounD: a roundabout (its geometry is not in the CSV files).
    Roundabout,
}

/// One recording.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Recording {
    /// The dataset.
    pub kind: DatasetKind,
    /// The recording's id.
    pub id: u32,
    /// The location's id.
    pub location: u32,
    /// Frames per second.
    pub frame_rate: f32,
    /// The speed limit, m/s (`None` where there is none).
    pub speed_limit: Option<f32>,
    /// The road.
    pub layout: Layout,
    /// Every track read, by id.
    pub tracks: Vec<Track>,
    /// The first [`MAX_KEPT_ROW_ERRORS`] rows left out, and why (empty
    /// under [`LoadPolicy::Strict`]).
    pub skipped: Vec<RowError>,
    /// Every row left out, counted (`skipped` holds the first of them).
    pub skipped_count: u64,
}

impl Recording {
    /// The track with `id`.
    #[must_use]
    pub fn track(&self, id: u32) -> Option<&Track> {
        self.tracks
            .binary_search_by_key(&id, |t| t.id)
            .ok()
            .and_then(|k| self.tracks.get(k))
    }

    /// Every track present at `frame`, with its state then.
    pub fn at_frame(&self, frame: u32) -> impl Iterator<Item = (&Track, &TrackState)> {
        self.tracks
            .iter()
            .filter_map(move |t| t.at(frame).map(|s| (t, s)))
    }
}

/// How a load treats a broken row.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, Serialize)]
pub enum LoadPolicy {
    /// The first broken row fails the load.
    Strict,
    /// A broken row is left out, counted in [`Recording::skipped_count`]
    /// and (the first [`MAX_KEPT_ROW_ERRORS`]) kept in [`Recording::skipped`].
    #[default]
    SkipBrokenRows,
}

/// A row that could not be read.
#[derive(Clone, Debug, PartialEq, Eq, Serialize)]
pub struct RowError {
    /// The file.
    pub file: PathBuf,
    /// Its line (1 is the header).
    pub line: u64,
    /// The column at fault, when one is.
    pub column: Option<&'static str>,
    /// What is wrong.
    pub why: String,
}

impl fmt::Display for RowError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}:{}: ", self.file.display(), self.line)?;
        if let Some(c) = self.column {
            write!(f, "column {c}: ")?;
        }
        f.write_str(&self.why)
    }
}

impl RowError {
    /// The error as one about the recording's meta data, which a load
    /// cannot go on without.
    #[must_use]
    pub fn into_meta(self) -> DatasetError {
        let why = match self.column {
            Some(c) => format!("line {}: column {c}: {}", self.line, self.why),
            None => format!("line {}: {}", self.line, self.why),
        };
        DatasetError::Meta {
            file: self.file,
            why,
        }
    }
}

/// Why a recording could not be loaded.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum DatasetError {
    /// A file could not be opened or read.
    Io {
        /// The file.
        path: PathBuf,
        /// The system's reason.
        why: String,
    },
    /// A file lacks a column the loader needs.
    MissingColumn {
        /// The file.
        file: PathBuf,
        /// The column.
        column: &'static str,
    },
    /// A broken row under [`LoadPolicy::Strict`].
    Row(RowError),
    /// The recording's meta data cannot be used.
    Meta {
        /// The file.
        file: PathBuf,
        /// What is wrong.
        why: String,
    },
}

impl fmt::Display for DatasetError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            DatasetError::Io { path, why } => write!(f, "{}: {why}", path.display()),
            DatasetError::MissingColumn { file, column } => {
                write!(f, "{}: no column {column:?}", file.display())
            }
            DatasetError::Row(e) => write!(f, "{e}"),
            DatasetError::Meta { file, why } => write!(f, "{}: {why}", file.display()),
        }
    }
}

impl std::error::Error for DatasetError {}

/// Loads recording `id` of `kind` from the folder `dir`.
///
/// # Errors
/// A missing file or column, unusable meta data, or (under
/// [`LoadPolicy::Strict`]) a broken row.
pub fn load(
    kind: DatasetKind,
    dir: &Path,
    id: u32,
    policy: LoadPolicy,
) -> Result<Recording, DatasetError> {
    read(kind, RecordingFiles::open(dir, id)?, id, policy)
}

/// Reads recording `id` of `kind` from its three files, wherever their
/// bytes come from (files, or memory: the fuzz target `highd_row`).
///
/// # Errors
/// As [`load`].
pub fn read(
    kind: DatasetKind,
    files: RecordingFiles<'_>,
    id: u32,
    policy: LoadPolicy,
) -> Result<Recording, DatasetError> {
    match kind {
        DatasetKind::HighD => highd::read(files, id, policy),
        DatasetKind::RounD => round::read(files, id, policy),
    }
}

/// One CSV file of a recording: its bytes, and the path errors name.
pub struct Source<'a> {
    /// The file's path (or the name errors give bytes from memory).
    pub path: PathBuf,
    /// Its bytes.
    pub reader: Box<dyn Read + 'a>,
}

impl Source<'static> {
    /// The file at `path`, opened.
    ///
    /// # Errors
    /// When it cannot be opened.
    pub fn file(path: PathBuf) -> Result<Self, DatasetError> {
        match std::fs::File::open(&path) {
            Ok(f) => Ok(Source {
                path,
                reader: Box::new(f),
            }),
            Err(e) => Err(DatasetError::Io {
                why: e.to_string(),
                path,
            }),
        }
    }
}

impl<'a> Source<'a> {
    /// Bytes in memory, named `path` in errors.
    #[must_use]
    pub fn bytes(path: impl Into<PathBuf>, bytes: &'a [u8]) -> Self {
        Source {
            path: path.into(),
            reader: Box::new(bytes),
        }
    }
}

/// The three files of one recording.
pub struct RecordingFiles<'a> {
    /// `NN_recordingMeta.csv`.
    pub recording_meta: Source<'a>,
    /// `NN_tracksMeta.csv`.
    pub tracks_meta: Source<'a>,
    /// `NN_tracks.csv`.
    pub tracks: Source<'a>,
}

impl RecordingFiles<'static> {
    /// The files `NN_recordingMeta.csv`, `NN_tracksMeta.csv` and
    /// `NN_tracks.csv` of recording `id` in `dir`, opened.
    ///
    /// # Errors
    /// When one cannot be opened.
    pub fn open(dir: &Path, id: u32) -> Result<Self, DatasetError> {
        let file = |suffix: &str| Source::file(dir.join(format!("{id:02}_{suffix}.csv")));
        Ok(RecordingFiles {
            recording_meta: file("recordingMeta")?,
            tracks_meta: file("tracksMeta")?,
            tracks: file("tracks")?,
        })
    }
}

/// What a track's meta row gives.
struct TrackMeta {
    class: VehicleClass,
    length: f32,
    width: f32,
    driving_direction: Option<u8>,
}

/// The broken rows of one load, under its policy.
struct Skipped {
    policy: LoadPolicy,
    rows: Vec<RowError>,
    count: u64,
}

impl Skipped {
    fn new(policy: LoadPolicy) -> Self {
        Skipped {
            policy,
            rows: Vec::new(),
            count: 0,
        }
    }

    /// Counts `error` and keeps it while fewer than
    /// [`MAX_KEPT_ROW_ERRORS`] are kept (or fails the load under the strict
    /// policy).
    fn keep(&mut self, error: RowError) -> Result<(), DatasetError> {
        match self.policy {
            LoadPolicy::Strict => Err(DatasetError::Row(error)),
            LoadPolicy::SkipBrokenRows => {
                self.count += 1;
                if self.rows.len() < MAX_KEPT_ROW_ERRORS {
                    self.rows.push(error);
                }
                Ok(())
            }
        }
    }
}

/// The tracks from their states (`(track id, line, state)` in file order)
/// and meta rows: states sorted by frame, a repeated frame or a track
/// without a meta row kept as broken.
fn assemble_tracks(
    file: &Path,
    states: Vec<(u32, u64, TrackState)>,
    meta: &BTreeMap<u32, TrackMeta>,
    skipped: &mut Skipped,
) -> Result<Vec<Track>, DatasetError> {
    let mut by_id: BTreeMap<u32, Vec<(u64, TrackState)>> = BTreeMap::new();
    for (id, line, state) in states {
        by_id.entry(id).or_default().push((line, state));
    }
    let mut tracks = Vec::with_capacity(by_id.len());
    for (id, mut rows) in by_id {
        let Some(m) = meta.get(&id) else {
            for (line, _) in &rows {
                skipped.keep(RowError {
                    file: file.to_owned(),
                    line: *line,
                    column: None,
                    why: format!("track {id} has no row in the tracks meta file"),
                })?;
            }
            continue;
        };
        rows.sort_by_key(|(line, s)| (s.frame, *line));
        let mut kept: Vec<TrackState> = Vec::with_capacity(rows.len());
        for (line, state) in rows {
            if kept.last().is_some_and(|last| last.frame == state.frame) {
                skipped.keep(RowError {
                    file: file.to_owned(),
                    line,
                    column: Some("frame"),
                    why: format!("frame {} of track {id} repeats", state.frame),
                })?;
                continue;
            }
            kept.push(state);
        }
        tracks.push(Track {
            id,
            class: m.class,
            length: m.length,
            width: m.width,
            driving_direction: m.driving_direction,
            states: kept,
        });
    }
    Ok(tracks)
}

/// Every row of a tracks meta file read with `parse` into the meta data of
/// the track its `id` column names; a broken row, or one whose track
/// already has a row, is kept as broken.
fn read_tracks_meta(
    t: &mut table::Table<'_>,
    id: table::Column,
    skipped: &mut Skipped,
    parse: impl Fn(&table::Row<'_>) -> Result<TrackMeta, RowError>,
) -> Result<BTreeMap<u32, TrackMeta>, DatasetError> {
    let mut meta = BTreeMap::new();
    for row in t.rows() {
        let parsed = row.and_then(|row| {
            let key = row.index(id)?;
            if meta.contains_key(&key) {
                return Err(row.error(Some(id), format!("track {key} repeats")));
            }
            Ok((key, parse(&row)?))
        });
        match parsed {
            Ok((key, m)) => {
                meta.insert(key, m);
            }
            Err(e) => skipped.keep(e)?,
        }
    }
    Ok(meta)
}

/// Every row of a tracks file read with `parse` into its track's id and
/// state, with the row's line; a broken row is kept as broken.
fn read_track_states(
    t: &mut table::Table<'_>,
    skipped: &mut Skipped,
    parse: impl Fn(&table::Row<'_>) -> Result<(u32, TrackState), RowError>,
) -> Result<Vec<(u32, u64, TrackState)>, DatasetError> {
    let mut states = Vec::new();
    for row in t.rows() {
        match row.and_then(|row| parse(&row).map(|(id, s)| (id, row.line(), s))) {
            Ok(s) => states.push(s),
            Err(e) => skipped.keep(e)?,
        }
    }
    Ok(states)
}

/// What every recording meta row gives: the frame rate (in
/// [`FRAME_RATE_RANGE`]), the location and the speed limit (none where it
/// is not positive; at most 100 m/s).
fn recording_basics(
    row: &table::Row<'_>,
    [rate, location, limit]: [table::Column; 3],
) -> Result<(f32, u32, Option<f32>), DatasetError> {
    let (lo, hi) = FRAME_RATE_RANGE;
    let frame_rate = row.number_in(rate, lo, hi).map_err(RowError::into_meta)?;
    let location = row.index(location).map_err(RowError::into_meta)?;
    let limit = row
        .number_in(limit, f32::MIN, MAX_SPEED_LIMIT)
        .map_err(RowError::into_meta)?;
    Ok((frame_rate, location, (limit > 0.0).then_some(limit)))
}

/// The physical ranges a row's numbers must lie in, `(lo, hi)`.
#[derive(Clone, Copy)]
enum Quantity {
    /// A coordinate, m.
    Position,
    /// A velocity component, m/s.
    Velocity,
    /// An acceleration component, m/s².
    Acceleration,
    /// A length or width, m.
    Size,
}

impl Quantity {
    const fn range(self) -> (f32, f32) {
        match self {
            Quantity::Position => (-MAX_ABS_POSITION, MAX_ABS_POSITION),
            Quantity::Velocity => (-MAX_ABS_SPEED, MAX_ABS_SPEED),
            Quantity::Acceleration => (-MAX_ROW_ACCEL, MAX_ROW_ACCEL),
            Quantity::Size => (0.0, MAX_VEHICLE_SIZE),
        }
    }
}

impl table::Row<'_> {
    /// `column` as a `quantity` within its physical range.
    fn quantity(&self, column: table::Column, quantity: Quantity) -> Result<f32, RowError> {
        let (lo, hi) = quantity.range();
        self.number_in(column, lo, hi)
    }
}
