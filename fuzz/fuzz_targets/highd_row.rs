//! highD tracks rows on arbitrary bytes (after the sample recording's
//! header, with its two meta files): never a panic, every state kept is
//! finite and within the loader's physical ranges, and the strict load
//! fails exactly when the lenient one left a row out.
#![no_main]

use ctrail_host::dataset::{
    self, DatasetKind, LoadPolicy, MAX_KEPT_ROW_ERRORS, RecordingFiles, Source,
};
use libfuzzer_sys::fuzz_target;

const META: &[u8] = include_bytes!("../../fixtures/datasets/highd/01_recordingMeta.csv");
const TRACKS_META: &[u8] = include_bytes!("../../fixtures/datasets/highd/01_tracksMeta.csv");
const HEADER: &[u8] = b"frame,id,x,y,width,height,xVelocity,yVelocity,xAcceleration,yAcceleration,frontSightDistance,backSightDistance,dhw,thw,ttc,precedingXVelocity,precedingId,followingId,leftPrecedingId,leftAlongsideId,leftFollowingId,rightPrecedingId,rightAlongsideId,rightFollowingId,laneId\n";

fn load(tracks: &[u8], policy: LoadPolicy) -> Result<dataset::Recording, dataset::DatasetError> {
    let files = RecordingFiles {
        recording_meta: Source::bytes("01_recordingMeta.csv", META),
        tracks_meta: Source::bytes("01_tracksMeta.csv", TRACKS_META),
        tracks: Source::bytes("01_tracks.csv", tracks),
    };
    dataset::read(DatasetKind::HighD, files, 1, policy)
}

fuzz_target!(|data: &[u8]| {
    let mut tracks = HEADER.to_vec();
    tracks.extend_from_slice(data);
    let lenient = load(&tracks, LoadPolicy::SkipBrokenRows).expect("the meta files are good");
    assert!(lenient.skipped.len() <= MAX_KEPT_ROW_ERRORS);
    assert!(lenient.skipped.len() as u64 <= lenient.skipped_count);
    for t in &lenient.tracks {
        assert!(t.states.windows(2).all(|w| w[0].frame < w[1].frame));
        for s in &t.states {
            let numbers = [s.x, s.y, s.heading, s.vx, s.vy, s.ax, s.ay];
            assert!(numbers.iter().all(|v| v.is_finite()), "{s:?}");
            assert!(s.x.abs() <= 1.0e5 + 50.0 && s.speed() <= 150.0, "{s:?}");
        }
    }
    let strict = load(&tracks, LoadPolicy::Strict);
    assert_eq!(strict.is_ok(), lenient.skipped_count == 0);
});
