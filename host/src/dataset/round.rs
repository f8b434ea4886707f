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
    DatasetError, DatasetKind, Layout, LoadPolicy, Recording, Skipped, TrackMeta, TrackState,
    VehicleClass, assemble_tracks, read_track_states, read_tracks_meta, recording_basics,
    recording_file,
};
use std::collections::BTreeMap;
use std::path::Path;

/// Loads rounD recording `id` from `dir`.
///
/// # Errors
/// See [`super::load`].
pub fn load(dir: &Path, id: u32, policy: LoadPolicy) -> Result<Recording, DatasetError> {
    let mut skipped = Skipped::new(policy);
    let (frame_rate, location, speed_limit) =
        recording_meta(&recording_file(dir, id, "recordingMeta"))?;
    let meta = tracks_meta(&recording_file(dir, id, "tracksMeta"), &mut skipped)?;
    let path = recording_file(dir, id, "tracks");
    let states = track_states(&path, &mut skipped)?;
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
    })
}

fn recording_meta(path: &Path) -> Result<(f32, u32, Option<f32>), DatasetError> {
    let mut t = Table::open(path)?;
    let [rate, location, limit] = [
        t.column("frameRate")?,
        t.column("locationId")?,
        t.column("speedLimit")?,
    ];
    let row = t.first_row()?;
    recording_basics(&row, [rate, location, limit])
}

fn tracks_meta(
    path: &Path,
    skipped: &mut Skipped,
) -> Result<BTreeMap<u32, TrackMeta>, DatasetError> {
    let mut t = Table::open(path)?;
    let [id, width, length, class] = [
        t.column("trackId")?,
        t.column("width")?,
        t.column("length")?,
        t.column("class")?,
    ];
    read_tracks_meta(&mut t, id, skipped, |row| {
        let class = VehicleClass::from_label(row.text(class));
        let (width, length) = (row.number(width)?, row.number(length)?);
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
    path: &Path,
    skipped: &mut Skipped,
) -> Result<Vec<(u32, u64, TrackState)>, DatasetError> {
    let mut t = Table::open(path)?;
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
            x: row.number(x)?,
            y: row.number(y)?,
            heading: row.number(heading)?.to_radians(),
            vx: row.number(vx)?,
            vy: row.number(vy)?,
            ax: row.number(ax)?,
            ay: row.number(ay)?,
            lane_id: None,
        };
        Ok((row.index(id)?, state))
    })
}
