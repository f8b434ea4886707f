//! rounD's three files of one recording.
//!
//! - `NN_recordingMeta.csv`: `frameRate`, `locationId`, `speedLimit` (m/s).
//! - `NN_tracksMeta.csv`: per `trackId` its `width`, `length` and `class`.
//! - `NN_tracks.csv`: per `frame` and `trackId` the centre `xCenter`,
//!   `yCenter` (local metres, y up), `heading` (degrees, counter-clockwise
//!   from +x), `xVelocity`, `yVelocity`, `xAcceleration`, `yAcceleration`.
//!   The lon/lat columns and `trackLifetime` are not read.
//!
//! The roundabout's geometry is not in these files (the dataset keeps it in
//! a map of its own): [`Layout::Roundabout`] carries none.

use super::table::Table;
use super::{
    DatasetError, DatasetKind, Layout, LoadPolicy, Quantity, Recording, RecordingFiles, Skipped,
    Source, TrackMeta, TrackState, VehicleClass, assemble_tracks, read_track_states,
    read_tracks_meta, recording_basics,
};
use std::collections::BTreeMap;

/// Reads rounD recording `id` from its files.
///
/// # Errors
/// See [`super::load`].
pub fn read(
    files: RecordingFiles<'_>,
    id: u32,
    policy: LoadPolicy,
) -> Result<Recording, DatasetError> {
    let mut skipped = Skipped::new(policy);
    let (frame_rate, location, speed_limit) = recording_meta(files.recording_meta)?;
    let meta = tracks_meta(files.tracks_meta, &mut skipped)?;
    let path = files.tracks.path.clone();
    let states = track_states(files.tracks, &mut skipped)?;
    let tracks = assemble_tracks(&path, states, &meta, &mut skipped)?;
    Ok(Recording {
        kind: DatasetKind::RounD,
        id,
        location,
        frame_rate,
        speed_limit,
        layout: Layout::Roundabout,
        tracks,
        skipped: skipped.rows,
        skipped_count: skipped.count,
    })
}

fn recording_meta(source: Source<'_>) -> Result<(f32, u32, Option<f32>), DatasetError> {
    let mut t = Table::open(source)?;
    let [rate, location, limit] = [
        t.column("frameRate")?,
        t.column("locationId")?,
        t.column("speedLimit")?,
    ];
    let row = t.first_row()?;
    recording_basics(&row, [rate, location, limit])
}

fn tracks_meta(
    source: Source<'_>,
    skipped: &mut Skipped,
) -> Result<BTreeMap<u32, TrackMeta>, DatasetError> {
    let mut t = Table::open(source)?;
    let [id, width, length, class] = [
        t.column("trackId")?,
        t.column("width")?,
        t.column("length")?,
        t.column("class")?,
    ];
    read_tracks_meta(&mut t, id, skipped, |row| {
        let class = VehicleClass::from_label(row.text(class));
        let (width, length) = (
            row.quantity(width, Quantity::Size)?,
            row.quantity(length, Quantity::Size)?,
        );
        // Pedestrians and bicycles carry no size in rounD.
        if class.is_motor_vehicle() && (length <= 0.0 || width <= 0.0) {
            return Err(row.error(None, "a vehicle's size must be positive"));
        }
        Ok(TrackMeta {
            class,
            length,
            width,
            driving_direction: None,
        })
    })
}

fn track_states(
    source: Source<'_>,
    skipped: &mut Skipped,
) -> Result<Vec<(u32, u64, TrackState)>, DatasetError> {
    let mut t = Table::open(source)?;
    let [frame, id, x, y, heading] = [
        t.column("frame")?,
        t.column("trackId")?,
        t.column("xCenter")?,
        t.column("yCenter")?,
        t.column("heading")?,
    ];
    let [vx, vy, ax, ay] = [
        t.column("xVelocity")?,
        t.column("yVelocity")?,
        t.column("xAcceleration")?,
        t.column("yAcceleration")?,
    ];
    read_track_states(&mut t, skipped, |row| {
        let state = TrackState {
            frame: row.index(frame)?,
            x: row.quantity(x, Quantity::Position)?,
            y: row.quantity(y, Quantity::Position)?,
            heading: row.number_in(heading, -360.0, 360.0)?.to_radians(),
            vx: row.quantity(vx, Quantity::Velocity)?,
            vy: row.quantity(vy, Quantity::Velocity)?,
            ax: row.quantity(ax, Quantity::Acceleration)?,
            ay: row.quantity(ay, Quantity::Acceleration)?,
            lane_id: None,
        };
        Ok((row.index(id)?, state))
    })
}
