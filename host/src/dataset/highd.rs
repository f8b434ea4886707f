//! highD's three files of one recording.
//!
//! - `NN_recordingMeta.csv`: `frameRate`, `locationId`, `speedLimit` (m/s,
//!   −1 for none), `upperLaneMarkings` and `lowerLaneMarkings` (the y of
//!   each marking, `;`-separated, top to bottom).
//! - `NN_tracksMeta.csv`: per `id` its `width` (the length along x),
//!   `height` (the width across), `class` and `drivingDirection`.
//! - `NN_tracks.csv`: per `frame` and `id` the bounding box's upper-left
//!   corner `x`, `y` and size `width`, `height`, `xVelocity`, `yVelocity`,
//!   `xAcceleration`, `yAcceleration` and `laneId`. The other columns
//!   (headways, neighbour ids) are not read.
//!
//! A state's centre is the box's centre; its heading is the direction of
//! its velocity, or of travel (`drivingDirection`) below 0.1 m/s.

use super::table::Table;
use super::{
    DatasetError, DatasetKind, Layout, LoadPolicy, Quantity, Recording, RecordingFiles, Skipped,
    Source, TrackMeta, TrackState, VehicleClass, assemble_tracks, read_track_states,
    read_tracks_meta, recording_basics,
};
use std::collections::BTreeMap;
use std::f32::consts::PI;

/// Reads highD recording `id` from its files.
///
/// # Errors
/// See [`super::load`].
pub fn read(
    files: RecordingFiles<'_>,
    id: u32,
    policy: LoadPolicy,
) -> Result<Recording, DatasetError> {
    let mut skipped = Skipped::new(policy);
    let (frame_rate, location, speed_limit, layout) = recording_meta(files.recording_meta)?;
    let meta = tracks_meta(files.tracks_meta, &mut skipped)?;
    let path = files.tracks.path.clone();
    let states = track_states(files.tracks, &meta, &mut skipped)?;
    let tracks = assemble_tracks(&path, states, &meta, &mut skipped)?;
    Ok(Recording {
        kind: DatasetKind::HighD,
        id,
        location,
        frame_rate,
        speed_limit,
        layout,
        tracks,
        skipped: skipped.rows,
        skipped_count: skipped.count,
    })
}

fn recording_meta(source: Source<'_>) -> Result<(f32, u32, Option<f32>, Layout), DatasetError> {
    let mut t = Table::open(source)?;
    let columns = [
        t.column("frameRate")?,
        t.column("locationId")?,
        t.column("speedLimit")?,
        t.column("upperLaneMarkings")?,
        t.column("lowerLaneMarkings")?,
    ];
    let [rate, location, limit, upper, lower] = columns;
    let row = t.first_row()?;
    let (frame_rate, location, speed_limit) = recording_basics(&row, [rate, location, limit])?;
    let markings = |column| -> Result<Vec<f32>, DatasetError> {
        let text = row.text(column);
        let values: Result<Vec<f32>, _> = text
            .split(';')
            .filter(|v| !v.trim().is_empty())
            .map(|v| {
                v.trim()
                    .parse::<f32>()
                    .ok()
                    .filter(|v| v.is_finite() && v.abs() <= super::MAX_ABS_POSITION)
                    .ok_or(v)
            })
            .collect();
        let values = values.map_err(|v| {
            row.error(Some(column), format!("{v:?} is not a number"))
                .into_meta()
        })?;
        if values.len() < 2 || values.windows(2).any(|w| matches!(w, [a, b] if a >= b)) {
            return Err(row
                .error(
                    Some(column),
                    format!("{text:?}: needs two or more markings, top to bottom"),
                )
                .into_meta());
        }
        Ok(values)
    };
    let layout = Layout::Highway {
        upper: markings(upper)?,
        lower: markings(lower)?,
    };
    Ok((frame_rate, location, speed_limit, layout))
}

fn tracks_meta(
    source: Source<'_>,
    skipped: &mut Skipped,
) -> Result<BTreeMap<u32, TrackMeta>, DatasetError> {
    let mut t = Table::open(source)?;
    let [id, width, height, class, direction] = [
        t.column("id")?,
        t.column("width")?,
        t.column("height")?,
        t.column("class")?,
        t.column("drivingDirection")?,
    ];
    read_tracks_meta(&mut t, id, skipped, |row| {
        let length = row.quantity(width, Quantity::Size)?;
        let breadth = row.quantity(height, Quantity::Size)?;
        let dir = row.integer(direction)?;
        let dir = u8::try_from(dir)
            .ok()
            .filter(|d| *d == 1 || *d == 2)
            .ok_or_else(|| row.error(Some(direction), format!("{dir} is neither 1 nor 2")))?;
        if length <= 0.0 || breadth <= 0.0 {
            return Err(row.error(Some(width), "a size must be positive"));
        }
        Ok(TrackMeta {
            class: VehicleClass::from_label(row.text(class)),
            length,
            width: breadth,
            driving_direction: Some(dir),
        })
    })
}

fn track_states(
    source: Source<'_>,
    meta: &BTreeMap<u32, TrackMeta>,
    skipped: &mut Skipped,
) -> Result<Vec<(u32, u64, TrackState)>, DatasetError> {
    let mut t = Table::open(source)?;
    let [frame, id, x, y, width, height] = [
        t.column("frame")?,
        t.column("id")?,
        t.column("x")?,
        t.column("y")?,
        t.column("width")?,
        t.column("height")?,
    ];
    let [vx, vy, ax, ay, lane] = [
        t.column("xVelocity")?,
        t.column("yVelocity")?,
        t.column("xAcceleration")?,
        t.column("yAcceleration")?,
        t.column("laneId")?,
    ];
    read_track_states(&mut t, skipped, |row| {
        let key = row.index(id)?;
        let (vx, vy) = (
            row.quantity(vx, Quantity::Velocity)?,
            row.quantity(vy, Quantity::Velocity)?,
        );
        let lane_id = row.integer(lane)?;
        let lane_id = i32::try_from(lane_id)
            .map_err(|_| row.error(Some(lane), format!("{lane_id} is out of range")))?;
        let towards_minus_x = meta
            .get(&key)
            .is_some_and(|m| m.driving_direction == Some(1));
        let heading = if vx.hypot(vy) >= 0.1 {
            vy.atan2(vx)
        } else if towards_minus_x {
            PI
        } else {
            0.0
        };
        let state = TrackState {
            frame: row.index(frame)?,
            x: row.quantity(x, Quantity::Position)? + row.quantity(width, Quantity::Size)? / 2.0,
            y: row.quantity(y, Quantity::Position)? + row.quantity(height, Quantity::Size)? / 2.0,
            heading,
            vx,
            vy,
            ax: row.quantity(ax, Quantity::Acceleration)?,
            ay: row.quantity(ay, Quantity::Acceleration)?,
            lane_id: Some(lane_id),
        };
        Ok((key, state))
    })
}
