//! `icaps soak`: the live path (camera → tabletop detector → pipeline → tracker → UDP and file
//! outputs) for a given time under injected faults, with the process's memory sampled as it
//! goes. The camera is the synthetic world behind the [`Capture`] interface the V4L2 and OpenNI2
//! drivers implement, so the device policy (timeouts, reconnection) is the deployed one.
//!
//! Faults, on a fixed schedule of the camera's buffers (every 30 s at 30 fps):
//! - a dropped frame every 97 buffers (the frame is rendered and never delivered);
//! - a corrupt (half-length) buffer every 151;
//! - a stalled device once per cycle: no buffer for `timeouts_before_reconnect` timeouts, so
//!   the source reconnects;
//! - a disconnection once per cycle: the device is gone and refuses the first two reopenings;
//! - the tracked object taken out of view for 30 frames of every 300 and put back;
//! - the UDP peer gone for 10 s of every 30 (sends fail, then reach it again).
//!
//! The report says what was injected, what the source and the sinks saw, how soon the track
//! had its object again after each return, and the resident memory over time.

use super::stream::{OutputOptions, SourceRunOptions, StreamReport, run_source};
use super::track::TrackOptions;
use crate::Category;
use crate::dataset::annotation::FrameData;
use crate::detect::{DetectingSource, Selection, TabletopParams};
use crate::report::TrackState;
use crate::sink::SinkSpec;
use crate::source::camera::CameraConfig;
use crate::source::depth_format::{ModeRequest, RawLayout};
use crate::source::live::{Capture, CaptureError, DeviceProblem, RawBuffer, StreamFormat};
use crate::source::{DepthSource, LiveSource, SourceError, SourceStatus};
use crate::world::scene::{SceneGenerator, SceneSpec, TargetMotion};
use crate::world::suite::SuiteSpec;
use std::net::UdpSocket;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// Buffers in one cycle of the fault schedule.
const CYCLE: u64 = 900;
/// Frames of each scene loop, and the window of them with the object out of view.
const SCENE_FRAMES: u32 = 300;
const REMOVED: (u32, u32) = (150, 180);
/// Reopenings a disconnected device refuses before it comes back.
const REFUSED_OPENS: u32 = 2;
/// Frames after its object's return within which a track counts as having it again.
const REACQUIRE_FRAMES: u64 = 10;

/// Options of `icaps soak`.
#[derive(Debug, Clone)]
pub struct SoakOptions {
    pub duration: Duration,
    /// One memory sample (and a printed line) every this long.
    pub sample_every: Duration,
    pub out: PathBuf,
    pub track: TrackOptions,
}

/// Faults the camera and the peer injected.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Injected {
    pub dropped_frames: u64,
    pub corrupt_frames: u64,
    pub stalls: u64,
    pub disconnections: u64,
    pub removals: u64,
    pub peer_outages: u64,
}

/// What the source reported (each a transient error the pipeline skipped past).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Seen {
    pub timeouts: u64,
    pub bad_buffers: u64,
    pub reconnections: u64,
    /// Other source errors (a lost device ends the run).
    pub other: u64,
}

/// One memory sample.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sample {
    pub t_s: f64,
    /// Resident set size, MiB (`/proc/self/statm`).
    pub rss_mib: f64,
    /// Buffers the camera delivered so far.
    pub frames: u64,
}

/// What a soak did.
#[derive(Debug)]
pub struct SoakReport {
    pub wall_s: f64,
    pub samples: Vec<Sample>,
    pub injected: Injected,
    pub seen: Seen,
    pub stream: StreamReport,
    /// Returns of the object to the view, and how many frames each took until the track
    /// reported it again (`None`: not within the run).
    pub reacquired: Vec<Option<u64>>,
    /// Frames the track still reported as tracking while its object was out of view, past the
    /// `lost.frames_to_lose` it may take to notice (over all removals).
    pub tracked_while_away: u64,
    /// Frames the object was out of view, past that allowance (over all removals).
    pub away_frames: u64,
    /// Datagrams the peer received in each of its windows (every window after an outage must
    /// have some).
    pub peer_windows: Vec<u64>,
}

impl SoakReport {
    /// The first sample after the warm-up (a minute, or a tenth of the run if shorter).
    pub fn warm(&self) -> Option<&Sample> {
        let warm_s = (self.wall_s / 10.0).min(60.0);
        self.samples.iter().find(|s| s.t_s >= warm_s)
    }

    /// Growth of the resident memory after the warm-up: the largest sample after it minus it,
    /// MiB.
    pub fn rss_growth_mib(&self) -> Option<f64> {
        let warm = self.warm()?;
        let max = self
            .samples
            .iter()
            .filter(|s| s.t_s >= warm.t_s)
            .map(|s| s.rss_mib)
            .fold(warm.rss_mib, f64::max);
        Some(max - warm.rss_mib)
    }

    /// The least-squares trend of the resident memory after the warm-up, MiB per hour: a leak
    /// shows as a steady climb, the encoder's tensors in flight at a sample only as scatter.
    pub fn rss_trend_mib_per_hour(&self) -> Option<f64> {
        let warm = self.warm()?;
        let after: Vec<&Sample> = self.samples.iter().filter(|s| s.t_s >= warm.t_s).collect();
        if after.len() < 3 {
            return None;
        }
        let n = after.len() as f64;
        let (mt, mr) = (
            after.iter().map(|s| s.t_s).sum::<f64>() / n,
            after.iter().map(|s| s.rss_mib).sum::<f64>() / n,
        );
        let cov: f64 = after.iter().map(|s| (s.t_s - mt) * (s.rss_mib - mr)).sum();
        let var: f64 = after.iter().map(|s| (s.t_s - mt).powi(2)).sum();
        (var > 0.0).then(|| cov / var * 3600.0)
    }

    /// The verdicts a supervisor checks: what failed, empty when everything held.
    pub fn problems(&self) -> Vec<String> {
        let mut out = Vec::new();
        if let Some(g) = self.rss_growth_mib()
            && g > 1.0
        {
            out.push(format!("resident memory grew {g:.2} MiB after the warm-up"));
        }
        let i = &self.injected;
        let s = &self.seen;
        if s.bad_buffers < i.corrupt_frames {
            out.push(format!(
                "{} corrupt buffers injected, {} reported",
                i.corrupt_frames, s.bad_buffers
            ));
        }
        if s.reconnections < i.stalls + i.disconnections {
            out.push(format!(
                "{} stalls and disconnections injected, {} reconnections",
                i.stalls + i.disconnections,
                s.reconnections
            ));
        }
        let late = self
            .reacquired
            .iter()
            .filter(|r| r.is_none_or(|f| f > REACQUIRE_FRAMES))
            .count();
        if late > 0 {
            out.push(format!(
                "{late} of {} returns of the object not tracked again within {REACQUIRE_FRAMES} \
                 frames",
                self.reacquired.len()
            ));
        }
        if self.tracked_while_away * 10 > self.away_frames {
            out.push(format!(
                "the track reported its object on {} of {} frames while it was out of view",
                self.tracked_while_away, self.away_frames
            ));
        }
        // The window before the first outage, and one after each.
        if self.peer_windows.iter().skip(1).any(|&n| n == 0) {
            out.push(format!(
                "the UDP peer received nothing in a window after an outage: {:?}",
                self.peer_windows
            ));
        }
        if self.stream.pipeline.stalls.tracker > 0 {
            out.push(format!(
                "the watchdog saw the tracker stall {} times",
                self.stream.pipeline.stalls.tracker
            ));
        }
        out
    }
}

/// What the camera and the harness share with the report.
#[derive(Debug, Default)]
struct Shared {
    delivered: AtomicU64,
    injected: Mutex<Injected>,
    /// The live frame index of each return of the object to the view, and of each removal.
    returns: Mutex<Vec<u64>>,
    removals: Mutex<Vec<u64>>,
}

/// The synthetic world as a depth camera, with the fault schedule.
struct SimCamera {
    spec: SceneSpec,
    generator: SceneGenerator,
    data: FrameData,
    bytes: Vec<u8>,
    format: StreamFormat,
    interval: Duration,
    next_due: Instant,
    deadline: Instant,
    calls: u64,
    /// Timeouts left in the current stall.
    stalling: u32,
    stall_timeouts: u32,
    /// Reopenings left to refuse after a disconnection.
    refusing: u32,
    /// The object is out of view (its removal counted, its return not yet delivered).
    away: bool,
    shared: Arc<Shared>,
}

impl SimCamera {
    fn new(spec: SceneSpec, duration: Duration, stall_timeouts: u32, shared: Arc<Shared>) -> Self {
        let k = spec.intrinsics;
        let interval = Duration::from_secs_f64(1.0 / f64::from(spec.rate_hz));
        let format = StreamFormat {
            pixel: "Z16",
            layout: RawLayout::packed(k.width, k.height),
            unit_m: Some(0.001),
            fps: spec.rate_hz,
        };
        let generator = SceneGenerator::new(spec.clone()).expect("a valid soak scene");
        let now = Instant::now();
        SimCamera {
            spec,
            generator,
            data: FrameData::empty(),
            bytes: Vec::with_capacity(format.layout.min_bytes()),
            format,
            interval,
            next_due: now,
            deadline: now + duration,
            calls: 0,
            stalling: 0,
            stall_timeouts,
            refusing: 0,
            away: false,
            shared,
        }
    }

    fn injected(&self, f: impl FnOnce(&mut Injected)) {
        if let Ok(mut i) = self.shared.injected.lock() {
            f(&mut i);
        }
    }

    /// Render the next frame of the world (a new scene after the last) into `bytes`, at the
    /// camera's rate.
    fn render(&mut self) -> Result<(), CaptureError> {
        let now = Instant::now();
        if let Some(wait) = self.next_due.checked_duration_since(now) {
            std::thread::sleep(wait);
        }
        self.next_due = self.next_due.max(now) + self.interval;
        let more = self
            .generator
            .next_frame(&mut self.data)
            .map_err(|e| CaptureError::Disconnected(e.to_string()))?;
        if !more {
            self.spec.seed += 1;
            self.generator = SceneGenerator::new(self.spec.clone())
                .map_err(|e| CaptureError::Disconnected(e.to_string()))?;
            self.generator
                .next_frame(&mut self.data)
                .map_err(|e| CaptureError::Disconnected(e.to_string()))?;
        }
        self.bytes.clear();
        self.bytes
            .extend(self.data.depth_mm.iter().flat_map(|v| v.to_le_bytes()));
        Ok(())
    }
}

impl Capture for SimCamera {
    fn device(&self) -> &str {
        "soak:synthetic"
    }

    fn open(&mut self, _request: ModeRequest) -> Result<StreamFormat, CaptureError> {
        if self.refusing > 0 {
            self.refusing -= 1;
            return Err(CaptureError::Disconnected("ENODEV: no such device".into()));
        }
        Ok(self.format)
    }

    fn start(&mut self) -> Result<(), CaptureError> {
        self.next_due = Instant::now();
        Ok(())
    }

    fn next_buffer(&mut self, timeout: Duration) -> Result<RawBuffer<'_>, CaptureError> {
        if Instant::now() >= self.deadline {
            return Err(CaptureError::EndOfStream);
        }
        if self.stalling > 0 {
            self.stalling -= 1;
            std::thread::sleep(timeout);
            return Err(CaptureError::Timeout);
        }
        self.calls += 1;
        let phase = self.calls % CYCLE;
        if phase == 300 {
            self.injected(|i| i.stalls += 1);
            self.stalling = self.stall_timeouts.saturating_sub(1);
            std::thread::sleep(timeout);
            return Err(CaptureError::Timeout);
        }
        if phase == 600 {
            self.injected(|i| i.disconnections += 1);
            self.refusing = REFUSED_OPENS;
            return Err(CaptureError::Disconnected(
                "EIO: the device went away".into(),
            ));
        }
        self.render()?;
        if self.calls % 97 == 50 {
            // This frame is lost on the way: deliver the next one.
            self.injected(|i| i.dropped_frames += 1);
            self.render()?;
        }
        let frame = self.data.annotation.frame;
        let removed = (REMOVED.0..REMOVED.1).contains(&frame);
        if removed && !self.away {
            // Counted once per removal, at the next frame to be delivered.
            self.away = true;
            self.injected(|i| i.removals += 1);
            if let Ok(mut r) = self.shared.removals.lock() {
                r.push(self.shared.delivered.load(Ordering::Relaxed));
            }
        }
        let corrupt = self.calls % 151 == 75;
        if corrupt {
            self.injected(|i| i.corrupt_frames += 1);
            let half = self.bytes.len() / 2;
            self.bytes.truncate(half);
        } else {
            let live_index = self.shared.delivered.fetch_add(1, Ordering::Relaxed);
            // The return: the first frame delivered with the object back.
            if self.away && !removed {
                self.away = false;
                if let Ok(mut r) = self.shared.returns.lock() {
                    r.push(live_index);
                }
            }
        }
        Ok(RawBuffer {
            bytes: &self.bytes,
            format: self.format,
            device_time_s: None,
        })
    }

    fn stop(&mut self) {}
}

/// Counts the source's errors by kind on their way to the pipeline.
struct Ledger<S> {
    inner: S,
    seen: Arc<Mutex<Seen>>,
}

impl<S: DepthSource> DepthSource for Ledger<S> {
    crate::source::forward_to_inner!(inner);

    fn notes(&self, out: &mut Vec<String>) {
        self.inner.notes(out);
    }

    fn fill(&mut self, frame: &mut crate::frame::DepthFrame) -> Result<SourceStatus, SourceError> {
        let r = self.inner.fill(frame);
        if let Err(e) = &r
            && let Ok(mut seen) = self.seen.lock()
        {
            match e {
                SourceError::Device {
                    problem: DeviceProblem::Timeout { .. },
                    ..
                } => seen.timeouts += 1,
                SourceError::Device {
                    problem: DeviceProblem::BadBuffer(_),
                    ..
                } => seen.bad_buffers += 1,
                SourceError::Device {
                    problem: DeviceProblem::Reconnected { .. },
                    ..
                } => seen.reconnections += 1,
                _ => seen.other += 1,
            }
        }
        r
    }
}

/// The scene the camera shows: the first synth275 scene with a can, the can alone on the
/// table, taken out of view and put back in every loop.
fn soak_scene() -> crate::Result<SceneSpec> {
    let mut suite = SuiteSpec::named("synth275")
        .ok_or_else(|| crate::Error::Usage("the synth275 suite is missing".into()))?;
    suite.frames_per_scene = SCENE_FRAMES;
    let mut spec = suite
        .scene_specs()
        .into_iter()
        .find(|s| s.targets.iter().any(|t| t.category == Category::Can))
        .ok_or_else(|| crate::Error::Usage("synth275 has no can scene".into()))?;
    spec.targets.retain(|t| t.category == Category::Can);
    spec.targets.truncate(1);
    spec.distractors.clear();
    spec.motions = vec![TargetMotion::Remove {
        target: 0,
        start: REMOVED.0,
        end: REMOVED.1,
    }];
    Ok(spec)
}

/// The UDP peer: bound for 20 s, gone for 10 s, again and again until `done`; returns the
/// datagrams it received in each bound window.
fn flaky_peer(port: u16, done: &AtomicBool, shared: &Shared) -> Vec<u64> {
    let mut windows = Vec::new();
    let mut buf = [0u8; 65536];
    while !done.load(Ordering::Relaxed) {
        let mut received = 0;
        if let Ok(socket) = UdpSocket::bind(("127.0.0.1", port)) {
            let _ = socket.set_read_timeout(Some(Duration::from_millis(100)));
            let until = Instant::now() + Duration::from_secs(20);
            while Instant::now() < until && !done.load(Ordering::Relaxed) {
                if socket.recv(&mut buf).is_ok() {
                    received += 1;
                }
            }
        }
        windows.push(received);
        if done.load(Ordering::Relaxed) {
            break;
        }
        if let Ok(mut i) = shared.injected.lock() {
            i.peer_outages += 1;
        }
        let until = Instant::now() + Duration::from_secs(10);
        while Instant::now() < until && !done.load(Ordering::Relaxed) {
            std::thread::sleep(Duration::from_millis(100));
        }
    }
    windows
}

/// Resident memory of this process, MiB (Linux; `None` elsewhere).
fn rss_mib() -> Option<f64> {
    let statm = std::fs::read_to_string("/proc/self/statm").ok()?;
    let pages: f64 = statm.split_whitespace().nth(1)?.parse().ok()?;
    Some(pages * 4096.0 / (1024.0 * 1024.0))
}

/// Run the soak; `on_sample` sees each memory sample as it is taken.
///
/// # Errors
/// The models, the outputs or the UDP port cannot be set up, or the source fails for good.
pub fn run(opts: &SoakOptions, on_sample: impl Fn(&Sample) + Sync) -> crate::Result<SoakReport> {
    let spec = soak_scene()?;
    let config = opts.track.load_config()?;
    let camera = CameraConfig {
        intrinsics: spec.intrinsics,
        depth_unit_m: 0.001,
    };
    let shared = Arc::new(Shared::default());
    let sim = SimCamera::new(
        spec,
        opts.duration,
        config.device.timeouts_before_reconnect,
        Arc::clone(&shared),
    );
    let live = LiveSource::new(sim, camera, config.device)?;
    let seen = Arc::new(Mutex::new(Seen::default()));
    let ledger = Ledger {
        inner: live,
        seen: Arc::clone(&seen),
    };
    let mut source = DetectingSource::new(
        ledger,
        TabletopParams::default(),
        Selection::Category(Category::Can),
    )
    .map_err(|e| crate::Error::Usage(e.to_string()))?;
    // A free port for the peer.
    let port = UdpSocket::bind("127.0.0.1:0")
        .and_then(|s| s.local_addr())
        .map_err(|e| crate::Error::Usage(format!("no UDP port for the soak's peer: {e}")))?
        .port();
    let run_opts = SourceRunOptions {
        categories: vec![Category::Can],
        objects_per_category: 1,
        realtime: true,
        track: opts.track.clone(),
        output: OutputOptions {
            out: opts.out.clone(),
            viz: None,
            viz_every: 1,
            sinks: vec![SinkSpec::Udp(format!("127.0.0.1:{port}"))],
            ros2: Default::default(),
        },
    };
    let done = AtomicBool::new(false);
    let start = Instant::now();
    let (stream, samples, peer_windows) = std::thread::scope(|scope| {
        let peer = scope.spawn(|| flaky_peer(port, &done, &shared));
        let sampler = scope.spawn(|| {
            let mut samples = Vec::new();
            let mut next = Duration::ZERO;
            while !done.load(Ordering::Relaxed) {
                if start.elapsed() >= next {
                    let s = Sample {
                        t_s: start.elapsed().as_secs_f64(),
                        rss_mib: rss_mib().unwrap_or(f64::NAN),
                        frames: shared.delivered.load(Ordering::Relaxed),
                    };
                    on_sample(&s);
                    samples.push(s);
                    next += opts.sample_every;
                }
                std::thread::sleep(Duration::from_millis(50));
            }
            samples
        });
        let stream = run_source(&mut source, "soak", &run_opts);
        done.store(true, Ordering::Relaxed);
        let samples = sampler.join().unwrap_or_default();
        let windows = peer.join().unwrap_or_default();
        (stream, samples, windows)
    });
    let stream = stream?;
    let wall_s = start.elapsed().as_secs_f64();
    // Returns too close to the end to have been tracked again are left out.
    let delivered = shared.delivered.load(Ordering::Relaxed);
    let mut returns = shared.returns.lock().map(|r| r.clone()).unwrap_or_default();
    returns.retain(|&r| r + 2 * REACQUIRE_FRAMES < delivered);
    let removals = shared
        .removals
        .lock()
        .map(|r| r.clone())
        .unwrap_or_default();
    let preds = crate::dataset::prediction::read_predictions(&opts.out.join("predictions.jsonl"))?;
    let mut tracked: Vec<u64> = preds
        .iter()
        .filter(|p| p.state.is_none_or(|s| s == TrackState::Tracking))
        .map(|p| u64::from(p.frame))
        .collect();
    tracked.sort_unstable();
    let reacquired = returns
        .iter()
        .map(|&r| {
            let i = tracked.partition_point(|&f| f < r);
            tracked.get(i).map(|&f| f - r)
        })
        .collect();
    // Each removal with the return that ended it; the first frames to lose are allowed.
    let allowance = u64::from(config.lost.frames_to_lose) + 1;
    let (mut tracked_while_away, mut away_frames) = (0, 0);
    for (&gone, &back) in removals.iter().zip(&returns) {
        let from = gone + allowance;
        if back > from {
            away_frames += back - from;
            let (a, b) = (
                tracked.partition_point(|&f| f < from),
                tracked.partition_point(|&f| f < back),
            );
            tracked_while_away += (b - a) as u64;
        }
    }
    let injected = shared.injected.lock().map(|i| *i).unwrap_or_default();
    let seen = seen.lock().map(|s| *s).unwrap_or_default();
    Ok(SoakReport {
        wall_s,
        samples,
        injected,
        seen,
        stream,
        reacquired,
        tracked_while_away,
        away_frames,
        peer_windows,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn report(rss: &[f64], reacquired: Vec<Option<u64>>, peer_windows: Vec<u64>) -> SoakReport {
        let samples = rss
            .iter()
            .enumerate()
            .map(|(i, &rss_mib)| Sample {
                t_s: i as f64 * 30.0,
                rss_mib,
                frames: i as u64 * 900,
            })
            .collect();
        SoakReport {
            wall_s: 30.0 * rss.len() as f64,
            samples,
            injected: Injected {
                corrupt_frames: 5,
                stalls: 2,
                disconnections: 2,
                ..Injected::default()
            },
            seen: Seen {
                bad_buffers: 5,
                reconnections: 4,
                ..Seen::default()
            },
            stream: StreamReport {
                pipeline: crate::pipeline::PipelineSummary {
                    frames_captured: 0,
                    frames_processed: 0,
                    frames_dropped: 0,
                    frames_skipped: 0,
                    first_skip: None,
                    interrupted: false,
                    pacing: Default::default(),
                    stalls: Default::default(),
                    wall_s: 0.0,
                    telemetry: crate::pipeline::Telemetry::new().report(),
                    histograms: crate::pipeline::Telemetry::new(),
                },
                pictures: 0,
                shapes: Vec::new(),
                sink_notes: Vec::new(),
                source_notes: Vec::new(),
            },
            reacquired,
            tracked_while_away: 0,
            away_frames: 100,
            peer_windows,
        }
    }

    #[test]
    fn a_soak_passes_only_when_memory_is_flat_and_every_fault_recovered() {
        // Warm-up: a tenth of a 180 s run, so the first sample at or after 18 s.
        let flat = report(
            &[10.0, 70.0, 70.2, 70.4, 70.9, 70.2],
            vec![Some(0), Some(3)],
            vec![5, 7],
        );
        assert_eq!(flat.warm().map(|s| s.t_s), Some(30.0));
        assert!((flat.rss_growth_mib().unwrap() - 0.9).abs() < 1e-9);
        // 70.0 → 70.9 → 70.2 over two minutes: 13.2 MiB an hour by least squares.
        let trend = flat.rss_trend_mib_per_hour().unwrap();
        assert!((trend - 13.2).abs() < 1e-6, "{trend}");
        assert!(flat.problems().is_empty(), "{:?}", flat.problems());

        let growing = report(&[10.0, 70.0, 70.0, 71.5], vec![], vec![]);
        assert!(
            growing.problems()[0].contains("grew 1.50 MiB"),
            "{:?}",
            growing.problems()
        );

        let late = report(&[70.0; 4], vec![Some(2), Some(11), None], vec![]);
        assert!(
            late.problems()[0].contains("2 of 3 returns"),
            "{:?}",
            late.problems()
        );

        let deaf = report(&[70.0; 4], vec![], vec![4, 0]);
        assert!(
            deaf.problems()[0].contains("UDP peer"),
            "{:?}",
            deaf.problems()
        );

        let mut unnoticed = report(&[70.0; 4], vec![], vec![]);
        unnoticed.seen.reconnections = 3;
        unnoticed.tracked_while_away = 40;
        let p = unnoticed.problems();
        assert!(p.iter().any(|p| p.contains("3 reconnections")), "{p:?}");
        assert!(p.iter().any(|p| p.contains("40 of 100 frames")), "{p:?}");
    }
}
