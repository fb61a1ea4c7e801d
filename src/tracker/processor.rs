//! The frame processor every command runs: all objects tracked in a stream, as a
//! [`FrameProcessor`]. `icaps track --dataset`, `icaps stream`, `icaps bench`, the demo and
//! live cameras push their frames through [`StreamTracker::process`]; an offline source differs
//! from a live one only in the pipeline's drop policy.
//!
//! A track starts either on the detection whose detector track hint is the one the user asked
//! for ([`StartOn::Hint`]), or on any detection of its category that no other track has taken
//! ([`StartOn::Unclaimed`]: a live camera, a recording without annotations); after that each
//! track picks its own detection by box overlap. The tracks are created up front (a fixed pool
//! of at most [`MAX_TRACKS`], as many as a report holds: no allocation while streaming); a lost
//! track returns to the pool and restarts on the next unclaimed detection.
//!
//! Output ids: a track started on its hint reports that hint. A pool track takes its id when it
//! starts ([`pool_id`]): the detector's track id of the detection it starts on, so that a
//! recording's own output names its objects as its annotations do, unless another running track
//! holds that id; otherwise it keeps its own, or takes the smallest free one.

use super::{TrackOutput, TrackState, Tracker};
use crate::filter::crop::DepthView;
use crate::frame::{DepthFrame, FrameDetection, MAX_DETECTIONS};
use crate::report::{FrameProcessor, PoseReport, StepError, TrackedObject};

pub use crate::report::MAX_TRACKS;

/// Which detection a waiting (or lost) track starts on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StartOn {
    /// The detection with this detector track hint (the object the user picked).
    Hint(u32),
    /// The first detection of the track's category that no running track uses this frame.
    Unclaimed,
}

/// How the tracks use the past.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Mode {
    /// Track: each frame continues from the last.
    #[default]
    Track,
    /// The paper's single-frame mode: every frame starts afresh from the track's own detection
    /// (its [`StartOn::Hint`]); a track without a hint reports nothing.
    SingleFrame,
}

/// One track of the stream: its tracker, its id in the outputs and how it starts.
#[derive(Debug)]
pub struct Track {
    pub tracker: Tracker,
    pub track_id: u32,
    pub start: StartOn,
    /// Box extents (diagonal 1) used until the shape is decoded.
    pub default_extents: [f32; 3],
}

/// More tracks were asked for than a stream runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error("{requested} tracks asked for; a stream runs 1 to {MAX_TRACKS}")]
pub struct TooManyTracks {
    pub requested: usize,
}

/// All tracks of a stream.
#[derive(Debug)]
pub struct StreamTracker {
    tracks: Box<[Track]>,
    mode: Mode,
}

impl StreamTracker {
    /// The stream's tracks.
    ///
    /// # Errors
    /// [`TooManyTracks`] for none or more than [`MAX_TRACKS`] (a report could not carry them).
    pub fn new(tracks: Vec<Track>, mode: Mode) -> Result<StreamTracker, TooManyTracks> {
        if tracks.is_empty() || tracks.len() > MAX_TRACKS {
            return Err(TooManyTracks {
                requested: tracks.len(),
            });
        }
        Ok(StreamTracker {
            tracks: tracks.into_boxed_slice(),
            mode,
        })
    }

    /// The tracks, in the order they were given.
    pub fn tracks(&self) -> &[Track] {
        &self.tracks
    }

    /// The tracks, to export their shapes after a run.
    pub fn tracks_mut(&mut self) -> &mut [Track] {
        &mut self.tracks
    }
}

/// Whether detection `d` may feed a track in `state` that starts on `start`, when the frame
/// has no detection with the track's own hint. Running tracks step first and claim their
/// detections; no other track may use a claimed one, so two tracks never follow one object.
fn eligible(d: &FrameDetection, claimed: bool, state: TrackState, start: StartOn) -> bool {
    match (state, start) {
        // A picked object waits for its own detection.
        (TrackState::Waiting, StartOn::Hint(h)) => d.track_hint == Some(h),
        // Otherwise (running, or lost and restarting on the unclaimed detection nearest its
        // last estimate, for a detector whose track ids change) any unclaimed detection.
        _ => !claimed,
    }
}

/// The id a pool track reports after (re)starting on a detection with detector track id `hint`:
/// `hint` unless another started track holds it, else its `own` id unless one holds that, else
/// the smallest id no other started track holds. `held` lists the ids of the other tracks that
/// have started.
fn pool_id(hint: Option<u32>, own: u32, held: &[u32]) -> u32 {
    let free = |id: &u32| !held.contains(id);
    hint.filter(free)
        .or(Some(own).filter(free))
        .unwrap_or_else(|| (0..).find(free).unwrap_or(own))
}

impl FrameProcessor for StreamTracker {
    /// Step every track on `frame` and report each estimate. A failed step is counted in the
    /// report's faults and the other tracks go on.
    ///
    /// Allocation-free outside tract; called once per frame on the tracker thread.
    fn process(&mut self, frame: &DepthFrame, report: &mut PoseReport) {
        let depth = DepthView {
            width: frame.width(),
            height: frame.height(),
            depth_mm: frame.depth_mm(),
        };
        // Running tracks go first and claim their detections; waiting ones may then start only
        // on what is left, so two tracks never follow one object.
        let mut claimed = [false; MAX_DETECTIONS];
        let mut order: heapless::Vec<usize, MAX_TRACKS> = heapless::Vec::new();
        for i in 0..self.tracks.len() {
            // `new` keeps the tracks within the capacity.
            let _ = order.push(i);
        }
        // Running tracks first, each group in the tracks' order (the index breaks ties: an
        // unstable sort that allocates nothing).
        order
            .sort_unstable_by_key(|&i| (self.tracks[i].tracker.state() != TrackState::Tracking, i));
        for &ti in &order {
            let track = &mut self.tracks[ti];
            let category = track.tracker.category();
            let state = track.tracker.state();
            // The track's candidates: a fixed-capacity stack list, with the index of each entry
            // in `frame.detections`.
            let mut candidates: heapless::Vec<FrameDetection, MAX_DETECTIONS> =
                heapless::Vec::new();
            let mut index: heapless::Vec<usize, MAX_DETECTIONS> = heapless::Vec::new();
            // A track started on a detector's track id follows that id while the detector
            // reports it: the detector's 2D association is evidence too (two objects of one
            // category crossing keep their tracks).
            let own = match track.start {
                StartOn::Hint(h) => frame
                    .detections
                    .iter()
                    .any(|d| d.category == category && d.track_hint == Some(h)),
                StartOn::Unclaimed => false,
            };
            for (di, d) in frame.detections.iter().enumerate() {
                let wanted = match self.mode {
                    Mode::Track if own => {
                        matches!(track.start, StartOn::Hint(h) if d.track_hint == Some(h))
                    }
                    Mode::Track => eligible(d, claimed[di], state, track.start),
                    Mode::SingleFrame => {
                        matches!(track.start, StartOn::Hint(h) if d.track_hint == Some(h))
                    }
                };
                if d.category == category && wanted {
                    // Both lists have the frame's detection capacity: neither can overflow.
                    let _ = candidates.push(*d);
                    let _ = index.push(di);
                }
            }
            let stepped: Result<Option<TrackOutput>, StepError> = match self.mode {
                Mode::Track => track
                    .tracker
                    .step(depth, frame.detection_mask(), &candidates)
                    .map(Some),
                Mode::SingleFrame => match candidates.first() {
                    Some(d) => track.tracker.restart(depth, frame.detection_mask(), d),
                    None => Ok(None),
                },
            };
            let out = match stepped {
                Ok(Some(out)) => out,
                Ok(None) => continue,
                Err(e) => {
                    report.step_failed(track.track_id, e);
                    continue;
                }
            };
            if let Some(&di) = out.detection.and_then(|i| index.get(i)) {
                claimed[di] = true;
                if out.initialised && track.start == StartOn::Unclaimed {
                    let hint = frame.detections[di].track_hint;
                    let mut held: heapless::Vec<u32, MAX_TRACKS> = heapless::Vec::new();
                    for (j, other) in self.tracks.iter().enumerate() {
                        if j != ti && other.tracker.starts() > 0 {
                            let _ = held.push(other.track_id);
                        }
                    }
                    let own = self.tracks[ti].track_id;
                    self.tracks[ti].track_id = pool_id(hint, own, &held);
                }
            }
            let track = &mut self.tracks[ti];
            let Some(pose) = out.pose else { continue };
            let extents = out.extents.unwrap_or(track.default_extents);
            let mut latent = heapless::Vec::new();
            if let Some(z) = track.tracker.latent() {
                // A latent longer than the report's capacity is cut (no shipped model has one).
                let n = z.len().min(latent.capacity());
                let _ = latent.extend_from_slice(&z[..n]);
            }
            report.push(TrackedObject {
                track_id: track.track_id,
                category,
                camera_from_object: pose,
                extents_m: extents.map(|e| e * pose.size_m),
                confidence: out.confidence,
                state: out.state,
                initialised: out.initialised,
                starts: track.tracker.starts(),
                refined: out.refined,
                latent,
                timings: out.times,
                skipped_refinement: out.skipped_refinement,
                keyframe: out.keyframe,
            });
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Category;
    use crate::codebook::{Codebook, CodebookHeader};
    use crate::geometry::Intrinsics;
    use crate::geometry::rotation_grid::{GridSpec, RotationGrid};
    use crate::nn::{CropEncoder, ModelError};
    use crate::report::StepError;
    use crate::tracker::TrackerParams;
    use std::path::PathBuf;

    const CROP_PX: usize = 16;
    const CODE_DIM: usize = 4;

    /// An encoder without a network: a crop's code is its mean and the means of two halves
    /// (enough for the filter to rank hypotheses), or it always fails.
    #[derive(Debug)]
    struct FakeEncoder {
        fails: bool,
    }

    impl CropEncoder for FakeEncoder {
        fn chunk(&self) -> usize {
            4
        }
        fn crop_len(&self) -> usize {
            CROP_PX * CROP_PX
        }
        fn code_dim(&self) -> usize {
            CODE_DIM
        }
        fn encode(&mut self, crops: &[f32], codes: &mut [f32]) -> Result<(), ModelError> {
            if self.fails {
                return Err(ModelError::Tract {
                    path: PathBuf::from("fake"),
                    message: "out of memory".into(),
                });
            }
            let n = CROP_PX * CROP_PX;
            for (crop, code) in crops.chunks(n).zip(codes.chunks_mut(CODE_DIM)) {
                let mean = |s: &[f32]| s.iter().sum::<f32>() / s.len().max(1) as f32;
                code.copy_from_slice(&[
                    1.0,
                    mean(crop),
                    mean(&crop[..n / 2]),
                    mean(&crop[n / 2..]),
                ]);
            }
            Ok(())
        }
    }

    fn codebook() -> Codebook {
        let grid = RotationGrid::new(GridSpec::level(0));
        let codes = (0..grid.len() * CODE_DIM)
            .map(|i| ((i * 7919) % 13) as f32 / 13.0 + 0.1)
            .collect();
        let header = CodebookHeader {
            category: Category::Can,
            encoder_sha256: "fake".into(),
            grid: grid.spec,
            count: grid.len(),
            code_dim: CODE_DIM,
            crop_px: CROP_PX,
            z0: 0.7,
            side_per_size: 0.9,
        };
        Codebook::from_codes(header, grid, codes).unwrap()
    }

    fn track(track_id: u32, fails: bool) -> Track {
        let mut params = TrackerParams::shipped(Category::Can).unwrap();
        params.filter.particles = 16;
        params.init.hypotheses = 16;
        params.init.steps = 1;
        let encoder: Box<dyn CropEncoder> = Box::new(FakeEncoder { fails });
        Track {
            tracker: Tracker::new(
                Category::Can,
                Intrinsics::NOCS_REAL,
                params,
                codebook(),
                vec![encoder],
                None,
            ),
            track_id,
            start: StartOn::Hint(7),
            default_extents: [0.5, 0.7, 0.5],
        }
    }

    /// A 640 × 480 frame with a can-sized patch of depth at 0.7 m and its detection (track
    /// hint 7).
    fn frame() -> DepthFrame {
        frame_with(&[(280, 7)])
    }

    /// A frame with one 80 × 100 px patch at 0.7 m and its detection per `(left edge, track
    /// hint)`, mask ids 1, 2, …
    fn frame_with(objects: &[(usize, u32)]) -> DepthFrame {
        let k = Intrinsics::NOCS_REAL;
        let mut f = DepthFrame::new(k.width, k.height);
        f.set_intrinsics(k).unwrap();
        let width = f.width() as usize;
        for (i, &(x0, hint)) in objects.iter().enumerate() {
            let (y0, x1, y1) = (200usize, x0 + 80, 300usize);
            let id = i as u8 + 1;
            for y in y0..y1 {
                for x in x0..x1 {
                    f.depth_mm_mut()[y * width + x] = 700;
                    f.detection_mask_mut()[y * width + x] = id;
                }
            }
            f.push_detection(FrameDetection {
                category: Category::Can,
                box_px: [x0 as f32, y0 as f32, x1 as f32, y1 as f32],
                score: 0.9,
                mask_id: id,
                track_hint: Some(hint),
            })
            .unwrap();
        }
        f
    }

    #[test]
    fn a_pool_track_takes_its_detections_id_unless_another_track_holds_it() {
        // The detector's id when free.
        assert_eq!(pool_id(Some(7), 0, &[]), 7);
        assert_eq!(pool_id(Some(7), 0, &[1, 2]), 7);
        // Held by another running track: its own id, else the smallest free one.
        assert_eq!(pool_id(Some(1), 0, &[1]), 0);
        assert_eq!(pool_id(Some(1), 0, &[1, 0]), 2);
        // A detector without ids: the track keeps its own unless it is taken.
        assert_eq!(pool_id(None, 3, &[0, 1]), 3);
        assert_eq!(pool_id(None, 1, &[0, 1]), 2);
    }

    #[test]
    fn a_track_whose_detection_jumps_away_is_lost_and_restarts_on_it() {
        let mut tracker = StreamTracker::new(vec![track(1, false)], Mode::Track).expect("one");
        let here = frame_with(&[(100, 7)]);
        let mut report = PoseReport::for_frame(&here);
        for _ in 0..4 {
            report.reset_for(&here);
            tracker.process(&here, &mut report);
        }
        assert_eq!(report.objects[0].state, TrackState::Tracking);
        // The object moves 400 px in one frame: no detection overlaps the track any more.
        let there = frame_with(&[(500, 7)]);
        let lose = TrackerParams::shipped(Category::Can)
            .unwrap()
            .lost
            .frames_to_lose;
        let mut states = Vec::new();
        for _ in 0..lose + 1 {
            report.reset_for(&there);
            tracker.process(&there, &mut report);
            let o = &report.objects[0];
            states.push((o.state, o.starts));
        }
        let lost_at = states.iter().position(|s| s.0 == TrackState::Lost);
        assert_eq!(lost_at, Some(lose as usize - 1), "{states:?}");
        assert_eq!(
            states.last(),
            Some(&(TrackState::Tracking, 2)),
            "{states:?}"
        );
        let u = report.objects[0].camera_from_object.translation_m;
        let uv = Intrinsics::NOCS_REAL.project(&u.into()).unwrap();
        assert!((500.0..580.0).contains(&uv.x), "restarted at u = {}", uv.x);
    }

    #[test]
    fn a_lost_track_never_restarts_on_a_detection_another_track_holds() {
        let mut one = track(1, false);
        let mut two = track(2, false);
        one.start = StartOn::Hint(7);
        two.start = StartOn::Hint(8);
        let mut tracker = StreamTracker::new(vec![one, two], Mode::Track).expect("two");
        let both = frame_with(&[(100, 7), (400, 8)]);
        let mut report = PoseReport::for_frame(&both);
        for _ in 0..3 {
            report.reset_for(&both);
            tracker.process(&both, &mut report);
        }
        assert_eq!(report.objects.len(), 2);
        // The second object leaves the view: its track is lost, and stays lost, with the first
        // object's detection the only one in the frame.
        let first_only = frame_with(&[(100, 7)]);
        for _ in 0..8 {
            report.reset_for(&first_only);
            tracker.process(&first_only, &mut report);
        }
        let second = &tracker.tracks()[1].tracker;
        assert_eq!(second.state(), TrackState::Lost);
        assert_eq!(second.starts(), 1, "restarted on the other track's object");
        assert_eq!(tracker.tracks()[0].tracker.starts(), 1);
        // It comes back: the lost track starts again on it.
        report.reset_for(&both);
        tracker.process(&both, &mut report);
        assert_eq!(tracker.tracks()[1].tracker.state(), TrackState::Tracking);
        assert_eq!(tracker.tracks()[1].tracker.starts(), 2);
    }

    #[test]
    fn a_failed_step_is_counted_and_the_other_tracks_go_on() {
        let mut tracker = StreamTracker::new(vec![track(1, false), track(2, true)], Mode::Track)
            .expect("two tracks");
        let f = frame();
        let mut report = PoseReport::for_frame(&f);
        tracker.process(&f, &mut report);
        assert_eq!(report.faults.step_errors, 1);
        assert_eq!(report.faults.last_step_error, Some((2, StepError::Encoder)));
        let ids: Vec<u32> = report.objects.iter().map(|o| o.track_id).collect();
        assert_eq!(ids, vec![1]);
        let o = &report.objects[0];
        assert!(o.initialised && o.starts == 1 && o.state == TrackState::Tracking);
        let failed = &tracker.tracks()[1].tracker;
        assert_eq!(
            failed.state(),
            TrackState::Waiting,
            "a failed start keeps the state"
        );
        assert!(
            failed
                .last_error()
                .is_some_and(|e| e.to_string().contains("out of memory"))
        );
        // The next frame: the good track goes on tracking, the failed one fails again.
        report.reset_for(&f);
        tracker.process(&f, &mut report);
        assert_eq!(report.faults.step_errors, 1);
        assert!(!report.objects[0].initialised);
    }

    #[test]
    fn every_track_a_stream_accepts_fits_its_report_and_more_are_refused() {
        let tracks = (0..MAX_TRACKS as u32).map(|i| track(i, false)).collect();
        let mut tracker = StreamTracker::new(tracks, Mode::Track).expect("a full pool");
        let f = frame();
        let mut report = PoseReport::for_frame(&f);
        tracker.process(&f, &mut report);
        assert_eq!(report.objects.len(), MAX_TRACKS);
        assert!(report.faults.is_clear(), "{:?}", report.faults);
        let too_many = (0..=MAX_TRACKS as u32).map(|i| track(i, false)).collect();
        let err = StreamTracker::new(too_many, Mode::Track).unwrap_err();
        assert_eq!(err.requested, MAX_TRACKS + 1);
        assert!(err.to_string().contains("1 to 16"), "{err}");
        assert!(StreamTracker::new(Vec::new(), Mode::Track).is_err());
    }

    #[test]
    fn single_frame_mode_starts_every_frame_afresh_on_the_tracks_own_detection() {
        let mut tracker =
            StreamTracker::new(vec![track(1, false)], Mode::SingleFrame).expect("one track");
        let f = frame();
        let mut report = PoseReport::for_frame(&f);
        for n in 1..=3 {
            report.reset_for(&f);
            tracker.process(&f, &mut report);
            let o = &report.objects[0];
            assert!(o.initialised);
            assert_eq!(o.starts, n);
        }
        // A frame without the track's detection has no estimate in this mode.
        let mut other = frame();
        other.detections[0].track_hint = Some(8);
        report.reset_for(&other);
        tracker.process(&other, &mut report);
        assert!(report.objects.is_empty());
    }
}
