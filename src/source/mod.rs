//! Depth sources: where frames come from. [`DepthSource`] is what the capture thread of
//! [`crate::pipeline::run`] drives; the implementations are a recorded dataset
//! in our layout ([`replay::ReplaySource`]), the live synthetic world
//! ([`synthetic::SyntheticSource`]), recordings in other layouts: TUM RGB-D
//! ([`tum::TumSource`]), a BOP scene ([`bop::BopSource`]), raw 16-bit dumps
//! ([`raw::RawSource`]) and ROS 2 bags ([`rosbag::RosbagSource`]), and live depth cameras ([`live::LiveSource`] over a V4L2 or OpenNI2
//! driver, features `v4l` and `openni`). The command line opens any of them from a string
//! such as `tum:DIR` or `v4l:/dev/video2` ([`crate::app::source_spec::SourceSpec`]).
//!
//! A source fills a caller-owned, preallocated [`DepthFrame`] (one copy from its own buffers)
//! with the depth, the detections and their masks. It never passes ground truth on.

pub mod bop;
pub mod camera;
pub mod depth_format;
pub mod device;
pub mod live;
#[cfg(feature = "openni")]
pub mod openni;
pub mod raw;
pub mod recorded;
pub mod replay;
pub mod rosbag;
#[cfg(feature = "world")]
pub mod synthetic;
#[cfg(all(test, feature = "world"))]
pub(crate) mod test_data;
pub mod tum;
#[cfg(all(feature = "v4l", target_os = "linux"))]
pub mod v4l;

pub use bop::BopSource;
pub use live::{DeviceProblem, LiveSource, open_live};
pub use raw::RawSource;
pub use replay::ReplaySource;
pub use rosbag::RosbagSource;
#[cfg(feature = "world")]
pub use synthetic::SyntheticSource;
pub use tum::TumSource;

use crate::dataset::{DatasetError, FrameData};
use crate::frame::{DepthFrame, FrameError};
use crate::geometry::Intrinsics;
use std::time::{Duration, Instant};

/// What [`DepthSource::fill`] did.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SourceStatus {
    /// The frame holds a new image.
    Frame,
    /// There are no more frames; the frame is unchanged.
    EndOfStream,
}

/// Why a source could not deliver a frame. [`SourceError::is_transient`] tells a bad frame
/// (skip it and go on) from a lost source (stop).
#[derive(Debug, thiserror::Error)]
pub enum SourceError {
    /// A recorded frame's file is missing, truncated or corrupt (the inner error names the
    /// file). Transient: the next frame may be fine.
    #[error("frame {frame}: {source}")]
    BadFrame { frame: u64, source: DatasetError },
    /// A frame's data does not fit the preallocated frame: too many detections (transient), or
    /// an image of the wrong size (not transient: the source and the frames disagree).
    #[error("frame {frame}: {source}")]
    DoesNotFit { frame: u64, source: FrameError },
    /// The recording cannot be used at all: `dataset.json` or the scene's annotations are
    /// missing or invalid, the scene is not in the dataset, a frame list or camera file is
    /// missing or malformed, or a recorded image has another size than the stream (every
    /// later frame would be wrong too). The inner error names the file.
    #[error(transparent)]
    Recording(DatasetError),
    /// The synthetic world could not render a frame (an invalid scene spec, or a bug).
    #[error("synthetic world, frame {frame}: {why}")]
    World { frame: u64, why: String },
    /// A live camera (V4L2, OpenNI2) failed; `device` is its path, URI or file. Transient when
    /// [`DeviceProblem::is_transient`] says so (a lost frame, a reconnection that worked).
    #[error("{device}: {problem}")]
    Device {
        device: String,
        problem: DeviceProblem,
    },
}

impl SourceError {
    /// Whether only this frame is lost and the stream can go on.
    pub fn is_transient(&self) -> bool {
        match self {
            SourceError::BadFrame { .. } => true,
            SourceError::DoesNotFit { source, .. } => {
                matches!(source, FrameError::TooManyDetections { .. })
            }
            SourceError::Device { problem, .. } => problem.is_transient(),
            SourceError::Recording(_) | SourceError::World { .. } => false,
        }
    }
}

/// A stream of depth frames. Driven from the capture thread, hence `Send`.
pub trait DepthSource: Send {
    /// The camera of every frame.
    fn intrinsics(&self) -> Intrinsics;

    /// Frame size `(width, height)`, pixels: the intrinsics' image size.
    fn size(&self) -> (u32, u32) {
        let k = self.intrinsics();
        (k.width, k.height)
    }

    /// How many frames the stream will yield, where that is known (a recording), for progress
    /// bars; `None` for a live or open-ended stream.
    fn frames_hint(&self) -> Option<u64> {
        None
    }

    /// The stream's nominal frame rate, Hz, where the source knows it (a recording's or a
    /// device's; what [`Pacing::Recorded`] calls real time).
    fn nominal_rate_hz(&self) -> Option<f32> {
        None
    }

    /// What the source's pacing had to correct so far (timestamps that were no numbers, clock
    /// jumps); nothing for a source that does not pace.
    fn pacing_faults(&self) -> PacingFaults {
        PacingFaults::default()
    }

    /// The name the recording's own ground truth gives the sequence (a dataset's scene), for
    /// the outputs: a prediction file written from it then evaluates against that recording.
    /// `None` for a source without one (a camera; the caller names the stream).
    fn sequence(&self) -> Option<&str> {
        None
    }

    /// What the source has to say at the end of a run (counts of what it dropped or could not
    /// match), one line each; nothing by default.
    fn notes(&self, _out: &mut Vec<String>) {}

    /// Fill `frame` (preallocated at [`DepthSource::size`]) with the next frame: depth,
    /// detections and detection mask, camera, index, timestamp, name and `capture_ms`. A paced
    /// source returns no earlier than the frame is due.
    ///
    /// # Errors
    /// A [`SourceError`]; when it [is transient](SourceError::is_transient) the frame is lost
    /// and the next call moves on to the one after it.
    fn fill(&mut self, frame: &mut DepthFrame) -> Result<SourceStatus, SourceError>;
}

/// The [`DepthSource`] methods a source adapter passes to the source it wraps in its field
/// `$inner` (all but `fill`, and `notes`, which an adapter adds to), for use inside an
/// `impl DepthSource for Adapter<S>` block: `crate::source::forward_to_inner!(inner);`.
macro_rules! forward_to_inner {
    ($inner:ident) => {
        fn intrinsics(&self) -> $crate::geometry::Intrinsics {
            self.$inner.intrinsics()
        }

        fn size(&self) -> (u32, u32) {
            self.$inner.size()
        }

        fn frames_hint(&self) -> Option<u64> {
            self.$inner.frames_hint()
        }

        fn nominal_rate_hz(&self) -> Option<f32> {
            self.$inner.nominal_rate_hz()
        }

        fn pacing_faults(&self) -> $crate::source::PacingFaults {
            self.$inner.pacing_faults()
        }

        fn sequence(&self) -> Option<&str> {
            self.$inner.sequence()
        }
    };
}
pub(crate) use forward_to_inner;

/// A boxed source is a source (so adapters such as [`crate::detect::DetectingSource`] wrap
/// whatever a [`SourceSpec`] opened).
impl<S: DepthSource + ?Sized> DepthSource for Box<S> {
    fn intrinsics(&self) -> Intrinsics {
        (**self).intrinsics()
    }

    fn size(&self) -> (u32, u32) {
        (**self).size()
    }

    fn frames_hint(&self) -> Option<u64> {
        (**self).frames_hint()
    }

    fn nominal_rate_hz(&self) -> Option<f32> {
        (**self).nominal_rate_hz()
    }

    fn pacing_faults(&self) -> PacingFaults {
        (**self).pacing_faults()
    }

    fn sequence(&self) -> Option<&str> {
        (**self).sequence()
    }

    fn notes(&self, out: &mut Vec<String>) {
        (**self).notes(out);
    }

    fn fill(&mut self, frame: &mut DepthFrame) -> Result<SourceStatus, SourceError> {
        (**self).fill(frame)
    }
}

/// How fast a recorded or simulated stream plays.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Pacing {
    /// Each frame as soon as it is ready (offline evaluation, benchmarks).
    AsFastAsPossible,
    /// Frames released at their recorded timestamps (dropped-frame gaps kept), time-scaled so
    /// that the stream's nominal frame interval becomes `1 / fps`: the stream's own rate plays
    /// in real time, twice it at double speed.
    Recorded { fps: f32 },
}

/// What a [`Pacer`] corrected: counted, said once when it first happens, and reported at the end
/// of a run ([`crate::pipeline::PipelineSummary::pacing`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
pub struct PacingFaults {
    /// Timestamps that were not finite numbers (the frame was released at once).
    pub bad_timestamps: u64,
    /// Gaps between frames longer than [`MAX_PACED_GAP_S`], either way (the pacing restarted).
    pub clock_jumps: u64,
}

/// Releases frames on time according to a [`Pacing`].
#[derive(Debug, Clone)]
pub(crate) struct Pacer {
    /// Wall seconds per recorded second (`None`: do not wait).
    time_scale: Option<f64>,
    /// Wall time and recorded timestamp of the frame the pacing counts from (the first frame,
    /// or the frame after a clock jump).
    origin: Option<(Instant, f64)>,
    /// The last finite timestamp seen.
    previous_s: Option<f64>,
    /// Timestamps that were not finite numbers (released at once).
    pub(crate) bad_timestamps: u64,
    /// Gaps between frames longer than [`MAX_PACED_GAP_S`] of wall time, either way (the
    /// pacing restarted at the frame after each gap).
    pub(crate) clock_jumps: u64,
}

/// The longest wall-clock wait between two consecutive frames the pacer keeps, seconds. A
/// longer gap (or a step back in time as long) is a clock jump: the frame is released at once
/// and the pacing counts from it, instead of sleeping for the gap.
pub(crate) const MAX_PACED_GAP_S: f64 = 10.0;

impl Pacer {
    /// What this pacer corrected so far.
    pub(crate) fn faults(&self) -> PacingFaults {
        PacingFaults {
            bad_timestamps: self.bad_timestamps,
            clock_jumps: self.clock_jumps,
        }
    }

    /// A pacer for a stream recorded at `nominal_rate_hz`. A non-positive or non-finite `fps`
    /// plays as fast as possible.
    pub(crate) fn new(pacing: Pacing, nominal_rate_hz: f32) -> Self {
        let time_scale = match pacing {
            Pacing::AsFastAsPossible => None,
            Pacing::Recorded { fps } => {
                let scale = nominal_rate_hz as f64 / fps as f64;
                (scale.is_finite() && scale > 0.0).then_some(scale)
            }
        };
        Pacer {
            time_scale,
            origin: None,
            previous_s: None,
            bad_timestamps: 0,
            clock_jumps: 0,
        }
    }

    /// Sleep until the frame recorded at `timestamp_s` is due (the first frame is due at once).
    /// Finish a frame a replay or the synthetic world produced into `data`: copy the
    /// intrinsics `k` and the observation into `frame`, name it `<stream>/<index>`, stamp the
    /// time since `start`, and wait until it is due.
    ///
    /// # Errors
    /// [`SourceError::DoesNotFit`] when the frame cannot hold the data.
    pub(crate) fn deliver(
        &mut self,
        data: &FrameData,
        (k, stream, index): (Intrinsics, &str, u64),
        start: std::time::Instant,
        frame: &mut DepthFrame,
    ) -> Result<SourceStatus, SourceError> {
        let does_not_fit = |source| SourceError::DoesNotFit {
            frame: index,
            source,
        };
        frame.set_intrinsics(k).map_err(does_not_fit)?;
        copy_observation(data, frame).map_err(does_not_fit)?;
        frame.set_name(format_args!("{stream}/{index:04}"));
        frame.capture_ms = (start.elapsed().as_secs_f64() * 1e3) as f32;
        self.wait_until_due(frame.timestamp_s);
        Ok(SourceStatus::Frame)
    }

    /// Any timestamp is survived: one that is not a finite number is released at once (and
    /// counted, with a warning the first time); a jump of more than [`MAX_PACED_GAP_S`] of wall
    /// time from the previous frame, forward or back, releases the frame at once and restarts
    /// the pacing from it (counted, with a warning each time).
    pub(crate) fn wait_until_due(&mut self, timestamp_s: f64) {
        let Some(scale) = self.time_scale else {
            return;
        };
        if !timestamp_s.is_finite() {
            self.bad_timestamps += 1;
            if self.bad_timestamps == 1 {
                eprintln!(
                    "warning: a frame's timestamp is {timestamp_s}: released without pacing \
                     (further ones are counted)"
                );
            }
            return;
        }
        let previous = self.previous_s.replace(timestamp_s);
        if let Some(prev) = previous
            && ((timestamp_s - prev) * scale).abs() > MAX_PACED_GAP_S
        {
            self.clock_jumps += 1;
            eprintln!(
                "warning: the recording's clock jumps by {:.3} s between two frames; the pacing \
                 restarts at this frame",
                timestamp_s - prev
            );
            self.origin = None;
        }
        let (t0, ts0) = *self.origin.get_or_insert((Instant::now(), timestamp_s));
        let Ok(due) = Duration::try_from_secs_f64(((timestamp_s - ts0) * scale).max(0.0)) else {
            return;
        };
        if let Some(wait) = due.checked_sub(t0.elapsed()) {
            std::thread::sleep(wait);
        }
    }
}

/// Copy a dataset frame's depth, detections and detection mask into `frame`: the one copy from
/// the source's buffers. The ground truth (`instance_mask`, `annotation.objects`) stays behind.
/// Allocation-free.
pub(crate) fn copy_observation(data: &FrameData, frame: &mut DepthFrame) -> Result<(), FrameError> {
    frame.copy_depth(&data.depth_mm)?;
    frame.copy_detection_mask(&data.detection_mask)?;
    frame.reset_detections();
    for d in &data.annotation.detections {
        frame.offer_detection(*d);
    }
    frame.index = data.annotation.frame as u64;
    frame.timestamp_s = data.annotation.timestamp_s;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The gap from one frame's timestamp to the next: a frame interval, a step back, a jump
    /// past the pacer's limit either way, or no number at all.
    fn gap() -> impl proptest::strategy::Strategy<Value = f64> {
        use proptest::prelude::*;
        prop_oneof![
            4 => 0.0..0.05f64,
            1 => -0.05..0.0f64,
            1 => Just(1e7),
            1 => Just(-1e7),
            1 => Just(1e300),
            1 => Just(f64::NAN),
            1 => Just(f64::INFINITY),
            1 => Just(f64::NEG_INFINITY),
        ]
    }

    proptest::proptest! {
        #![proptest_config(proptest::prelude::ProptestConfig::with_cases(48))]
        /// Any run of timestamps, however broken: no panic, no wait past the pacer's limit
        /// (at this speed, 1e-5 of recorded time, a few milliseconds of frame intervals), and
        /// every timestamp that is no number counted.
        #[test]
        fn the_pacer_survives_any_timestamps(
            start in proptest::prop_oneof![proptest::num::f64::ANY, -1e9..1e9f64],
            gaps in proptest::collection::vec(gap(), 1..60),
        ) {
            let mut pacer = Pacer::new(Pacing::Recorded { fps: 3e6 }, 30.0);
            let mut t = start;
            let mut bad = u64::from(!start.is_finite());
            pacer.wait_until_due(t);
            for g in gaps {
                // A gap that is no number stands for a frame whose timestamp is none.
                let next = if g.is_finite() { t + g } else { g };
                bad += u64::from(!next.is_finite());
                let before = Instant::now();
                pacer.wait_until_due(next);
                proptest::prop_assert!(before.elapsed() < Duration::from_millis(500));
                if next.is_finite() {
                    t = next;
                }
            }
            proptest::prop_assert_eq!(pacer.faults().bad_timestamps, bad);
        }
    }

    #[test]
    fn transient_errors_are_the_per_frame_ones() {
        let bad = SourceError::BadFrame {
            frame: 3,
            source: DatasetError::Missing {
                path: "x/0003_depth.png".into(),
                what: "depth image".into(),
            },
        };
        assert!(bad.is_transient());
        assert!(bad.to_string().contains("x/0003_depth.png"), "{bad}");
        let many = SourceError::DoesNotFit {
            frame: 1,
            source: FrameError::TooManyDetections { capacity: 32 },
        };
        assert!(many.is_transient());
        let size = SourceError::DoesNotFit {
            frame: 1,
            source: FrameError::SizeMismatch {
                buffer: crate::frame::FrameBuffer::Depth,
                expected: 4,
                got: 5,
            },
        };
        assert!(!size.is_transient());
        let lost = SourceError::Recording(DatasetError::Missing {
            path: "x/dataset.json".into(),
            what: "dataset.json".into(),
        });
        assert!(!lost.is_transient());
    }

    #[test]
    fn recorded_pacing_releases_frames_on_their_timestamps() {
        // 100 Hz recording played at 200 fps: 10 ms recorded = 5 ms of wall time.
        let mut p = Pacer::new(Pacing::Recorded { fps: 200.0 }, 100.0);
        let t0 = Instant::now();
        p.wait_until_due(1.0);
        assert!(
            t0.elapsed() < Duration::from_millis(3),
            "first frame at once"
        );
        p.wait_until_due(1.04); // 40 ms recorded → 20 ms
        let e = t0.elapsed();
        assert!(e >= Duration::from_millis(20), "{e:?}");
        let mut fast = Pacer::new(Pacing::AsFastAsPossible, 100.0);
        let t1 = Instant::now();
        fast.wait_until_due(0.0);
        fast.wait_until_due(100.0);
        assert!(t1.elapsed() < Duration::from_millis(5));
    }

    #[test]
    fn pacing_survives_any_timestamp() {
        // Real time at 30 Hz: a huge, a non-finite, a backward and a 10⁹ s jump are each
        // released at once, and the pacing goes on from the frame after a jump.
        let mut p = Pacer::new(Pacing::Recorded { fps: 30.0 }, 30.0);
        let t0 = Instant::now();
        for ts in [1.0, 1e300, f64::NAN, f64::INFINITY, 1.0 + 1e9, -5.0] {
            p.wait_until_due(ts);
        }
        assert!(
            t0.elapsed() < Duration::from_millis(200),
            "{:?}",
            t0.elapsed()
        );
        assert_eq!(p.bad_timestamps, 2);
        // 1 → 1e300, 1e300 → 1 + 1e9 and 1 + 1e9 → −5 are jumps.
        assert_eq!(p.clock_jumps, 3);
        let t1 = Instant::now();
        p.wait_until_due(-4.95); // 50 ms after the last frame: paced again
        let waited = t1.elapsed();
        assert!(waited >= Duration::from_millis(40), "{waited:?}");
    }
}
