//! The real-time loop: source → capture thread → [`FrameExchange`] → tracker thread → sinks.
//!
//! [`run`] starts a capture thread (inside `std::thread::scope`) that fills preallocated frames
//! from a [`DepthSource`] and publishes them; the calling thread is the tracker thread: it takes
//! a frame, hands it to a [`FrameProcessor`], returns the frame, and publishes the
//! [`PoseReport`] to every [`PoseSink`]. Memory is fixed after start-up: the exchange's frames
//! and the telemetry are allocated once (the source's decoder and the sinks' writers may
//! allocate on their own).
//!
//! The pipeline knows nothing about tracking: the processor is any type that turns a frame into
//! a report.
//!
//! Ending: at the end of the stream the capture thread closes the exchange and the tracker
//! drains what is left (the newest frame under [`DropPolicy::LatestWins`], every frame in order
//! under [`DropPolicy::Block`]). A transient source error skips the frame and goes on; a fatal
//! one ends the stream the same way and [`run`] returns it after finishing the sinks. A sink
//! error stops both threads at once. A panic in either thread (a bug in a driver, a decoder or
//! the processor) stops the other one too: the capture thread closes the exchange however it
//! ends, the tracker side asks the capture side to stop, and [`run`] returns
//! [`PipelineError::Panicked`] after finishing the sinks, instead of hanging.
//!
//! Stopping: a stop request ([`request_stop`], which the `icaps` binary's SIGINT/SIGTERM handler
//! calls) ends capture at the next frame; the frames already captured are processed and
//! published, the sinks are finished, and the summary says [`PipelineSummary::interrupted`]. A
//! prediction file is never left with half a line.
//!
//! Watching: a third thread ([`watchdog`]) reports a stage that stays inside one call (the
//! source's `fill`, or the processor and the sinks on one frame) longer than
//! [`PipelineConfig::stall_after_ms`], on stderr as it happens and in
//! [`PipelineSummary::stalls`].

pub mod exchange;
pub mod telemetry;
pub mod watchdog;

pub use crate::report::FrameProcessor;
pub use exchange::{ExchangeStats, FrameExchange};
pub use telemetry::{FaultCounts, Stage, Telemetry, TelemetryReport};
pub use watchdog::StallCounts;

use crate::frame::DepthFrame;
use crate::report::{PoseReport, StageTimings};
use crate::sink::{PoseSink, SinkError};
use crate::source::{DepthSource, SourceError, SourceStatus};
use crossbeam::utils::Backoff;
use serde::{Deserialize, Serialize};
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::Thread;
use std::time::{Duration, Instant};
use watchdog::{StageClocks, Watched};

/// The process's stop request: set once (by the binary's signal handler), read by every
/// capture thread before each frame.
static STOP_REQUESTED: AtomicBool = AtomicBool::new(false);

/// Ask every running (and later) [`run`] to stop after the frame it is capturing: what was
/// captured is processed, the sinks are finished. Async-signal-safe (one atomic store).
pub fn request_stop() {
    STOP_REQUESTED.store(true, Ordering::SeqCst);
}

/// Whether [`request_stop`] was called.
pub fn stop_requested() -> bool {
    STOP_REQUESTED.load(Ordering::SeqCst)
}

/// How long a thread with nothing to do sleeps before looking again (it is woken earlier when
/// the other side hands something over).
const IDLE_WAIT: Duration = Duration::from_millis(1);

/// Why a [`run`] ended early.
#[derive(Debug, thiserror::Error)]
pub enum PipelineError {
    /// The source failed for good (the frames before were processed and published).
    #[error(transparent)]
    Source(#[from] SourceError),
    /// A sink could not write (both threads stopped).
    #[error(transparent)]
    Sink(#[from] SinkError),
    /// A thread of the pipeline panicked (a bug): the other one was stopped, the sinks were
    /// finished, and the run ends with this instead of hanging or aborting.
    #[error("the {thread} thread stopped on a panic: {message}")]
    Panicked {
        /// `capture` or `tracker`.
        thread: &'static str,
        message: String,
    },
}

/// What a pipeline thread ended with: its own result, or [`PipelineError::Panicked`] with the
/// message its panic carried (`panic!`'s text, or a placeholder for other payloads).
fn finished_thread<T, E: Into<PipelineError>>(
    thread: &'static str,
    ended: std::thread::Result<Result<T, E>>,
) -> Result<T, PipelineError> {
    let payload = match ended {
        Ok(r) => return r.map_err(Into::into),
        Err(payload) => payload,
    };
    let message = if let Some(s) = payload.downcast_ref::<&str>() {
        (*s).to_string()
    } else if let Some(s) = payload.downcast_ref::<String>() {
        s.clone()
    } else {
        "(no message)".to_string()
    };
    Err(PipelineError::Panicked { thread, message })
}

/// Closes the exchange when the capture thread ends, however it ends (a panic in a driver or a
/// decoder included), so the tracker thread never waits for frames that will not come.
struct CloseOnExit<'a> {
    exchange: &'a FrameExchange,
    tracker: &'a Thread,
}

impl Drop for CloseOnExit<'_> {
    fn drop(&mut self) {
        self.exchange.close();
        self.tracker.unpark();
    }
}

/// What happens when the tracker is slower than the source.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DropPolicy {
    /// Live sensors: the tracker always gets the newest frame; stale frames are dropped and
    /// counted. The capture thread never waits.
    LatestWins,
    /// Offline evaluation: the capture thread waits for room, every frame is processed in
    /// order, nothing is dropped.
    Block,
}

impl DropPolicy {
    /// The name used in config files: `latest_wins` or `block`.
    pub fn name(self) -> &'static str {
        match self {
            DropPolicy::LatestWins => "latest_wins",
            DropPolicy::Block => "block",
        }
    }
}

/// How [`run`] moves frames.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PipelineConfig {
    /// Frames that may wait between the capture and tracker threads (at least 1).
    pub queue_frames: usize,
    /// Time budget of one frame on the tracker thread (process and publish), milliseconds; a
    /// frame over it counts as an overrun of [`Stage::Total`].
    pub frame_budget_ms: f32,
    pub drop_policy: DropPolicy,
    /// A stage inside one call for longer than this is reported by the watchdog,
    /// milliseconds (0: no watchdog).
    pub stall_after_ms: u32,
}

impl Default for PipelineConfig {
    /// The shipped defaults (`firmware_config/tracker.toml`): 3 frames, 33 ms, latest wins, a
    /// stall after 5 s.
    fn default() -> Self {
        PipelineConfig {
            queue_frames: 3,
            frame_budget_ms: 33.0,
            drop_policy: DropPolicy::LatestWins,
            stall_after_ms: 5000,
        }
    }
}

/// What a [`run`] did.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PipelineSummary {
    /// Frames the source delivered and the capture thread published.
    pub frames_captured: u64,
    /// Frames processed and published to the sinks.
    pub frames_processed: u64,
    /// Published frames that were never processed (latest frame wins).
    pub frames_dropped: u64,
    /// Frames the source lost to transient errors (skipped).
    pub frames_skipped: u64,
    /// The error of the first skipped frame, if any (it names the frame and the file).
    pub first_skip: Option<String>,
    /// The run was stopped by a stop request ([`request_stop`]) before the stream ended;
    /// every frame captured until then was processed and published.
    pub interrupted: bool,
    /// What the source's pacing corrected (timestamps that were no numbers, clock jumps).
    #[serde(default)]
    pub pacing: crate::source::PacingFaults,
    /// The calls the watchdog saw overstay [`PipelineConfig::stall_after_ms`].
    #[serde(default)]
    pub stalls: StallCounts,
    /// Wall time of the run, seconds.
    pub wall_s: f64,
    pub telemetry: TelemetryReport,
    /// The statistics behind `telemetry`, to merge several runs ([`Telemetry::merge`]).
    #[serde(skip)]
    pub histograms: Telemetry,
}

/// What the capture thread reports back.
#[derive(Debug, Default)]
struct CaptureOutcome {
    skipped: u64,
    first_skip: Option<String>,
    /// Capture ended on a stop request, not at the end of the stream.
    interrupted: bool,
}

/// Run `source` through `processor` into `sinks` until the stream ends.
///
/// The capture thread runs `source`; the calling thread runs `processor` and the sinks. Every
/// sink is finished (flushed) before returning, also after an error.
///
/// # Errors
/// [`PipelineError::Source`] when the source fails in a way that is not transient (the frames
/// before it were processed and published); [`PipelineError::Sink`] when a sink fails (both
/// threads stop at once); [`PipelineError::Panicked`] when the source or the processor panics
/// (the other thread is stopped and the sinks are finished first).
pub fn run<S, P>(
    source: &mut S,
    processor: &mut P,
    sinks: &mut [&mut dyn PoseSink],
    config: &PipelineConfig,
) -> Result<PipelineSummary, PipelineError>
where
    S: DepthSource + ?Sized,
    P: FrameProcessor + ?Sized,
{
    run_until(source, processor, sinks, config, &STOP_REQUESTED)
}

/// [`run`], stopped by `stop` instead of the process's stop request (a caller's own flag: a
/// test, or an embedding application's shutdown).
///
/// # Errors
/// As [`run`].
pub fn run_until<S, P>(
    source: &mut S,
    processor: &mut P,
    sinks: &mut [&mut dyn PoseSink],
    config: &PipelineConfig,
    stop: &AtomicBool,
) -> Result<PipelineSummary, PipelineError>
where
    S: DepthSource + ?Sized,
    P: FrameProcessor + ?Sized,
{
    let (width, height) = source.size();
    let exchange = FrameExchange::new(config.queue_frames, width, height);
    let mut telemetry = Telemetry::new();
    // A budget of 0 is "none" (offline evaluation): no frame counts as an overrun.
    if config.frame_budget_ms > 0.0
        && let Ok(budget) = Duration::try_from_secs_f64(config.frame_budget_ms as f64 / 1e3)
    {
        telemetry.set_budget(Stage::Total, budget);
    }
    let policy = config.drop_policy;
    let tracker_thread = std::thread::current();
    let start = Instant::now();
    let clocks = StageClocks::new();
    let stall_after = Duration::from_millis(config.stall_after_ms.into());

    let (tracked, captured, stalls) = std::thread::scope(|scope| {
        let watchdog = (config.stall_after_ms > 0)
            .then(|| scope.spawn(|| watchdog::watch(&clocks, stall_after)));
        let capture =
            scope.spawn(|| capture_loop(source, &exchange, policy, &tracker_thread, stop, &clocks));
        let capture_thread = capture.thread().clone();
        // A panicking processor must still stop the capture thread, or the scope would wait
        // for it for ever.
        let tracked = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
            track_loop(
                &exchange,
                &mut *processor,
                &mut *sinks,
                policy,
                &mut telemetry,
                &capture_thread,
                &clocks,
            )
        }));
        if !matches!(tracked, Ok(Ok(()))) {
            exchange.request_stop();
            capture_thread.unpark();
        }
        let captured = capture.join();
        clocks.finish();
        // The watchdog only reads atomics and prints: it has nothing to panic on.
        let stalls = watchdog.map_or_else(StallCounts::default, |w| {
            w.thread().unpark();
            w.join().unwrap_or_default()
        });
        (tracked, captured, stalls)
    });
    let tracked = finished_thread("tracker", tracked);
    let captured = finished_thread("capture", captured);

    // Finish every sink, keeping the first error (a failed run's own error comes first).
    let mut finished: Result<(), SinkError> = Ok(());
    for sink in sinks.iter_mut() {
        let r = sink.finish();
        if finished.is_ok() {
            finished = r;
        }
    }
    tracked?;
    let outcome = captured?;
    finished?;

    let stats = exchange.stats();
    telemetry.set_dropped(stats.dropped);
    Ok(PipelineSummary {
        frames_captured: stats.published,
        frames_processed: telemetry.count(Stage::Total),
        frames_dropped: stats.dropped,
        frames_skipped: outcome.skipped,
        first_skip: outcome.first_skip,
        interrupted: outcome.interrupted,
        pacing: source.pacing_faults(),
        stalls,
        wall_s: start.elapsed().as_secs_f64(),
        telemetry: telemetry.report(),
        histograms: telemetry,
    })
}

/// The capture thread: fill frames and publish them until the stream ends, the source fails,
/// the tracker asks to stop or `stop` is set; then close the exchange.
fn capture_loop<S: DepthSource + ?Sized>(
    source: &mut S,
    exchange: &FrameExchange,
    policy: DropPolicy,
    tracker: &Thread,
    stop: &AtomicBool,
    clocks: &StageClocks,
) -> Result<CaptureOutcome, SourceError> {
    let _close = CloseOnExit { exchange, tracker };
    let mut outcome = CaptureOutcome::default();
    let result = loop {
        if stop.load(Ordering::SeqCst) {
            outcome.interrupted = true;
            break Ok(());
        }
        let acquired = wait_for(exchange, || match policy {
            DropPolicy::LatestWins => exchange.acquire(),
            DropPolicy::Block => exchange.try_acquire(),
        });
        let Some(mut frame) = acquired else {
            break Ok(()); // stop requested
        };
        clocks.enter(Watched::Capture, Instant::now());
        let filled = source.fill(&mut frame);
        clocks.leave(Watched::Capture);
        match filled {
            Ok(SourceStatus::Frame) => {
                let published = match policy {
                    DropPolicy::LatestWins => {
                        exchange.publish(frame);
                        true
                    }
                    DropPolicy::Block => publish_blocking(exchange, frame, tracker),
                };
                tracker.unpark();
                if !published {
                    break Ok(());
                }
            }
            Ok(SourceStatus::EndOfStream) => {
                exchange.recycle(frame);
                break Ok(());
            }
            Err(e) if e.is_transient() => {
                exchange.recycle(frame);
                outcome.skipped += 1;
                if outcome.first_skip.is_none() {
                    outcome.first_skip = Some(e.to_string());
                }
            }
            Err(e) => {
                exchange.recycle(frame);
                break Err(e);
            }
        }
        if exchange.stop_requested() {
            break Ok(());
        }
    };
    result.map(|()| outcome)
}

/// Publish without dropping: wait while the filled queue is full. `false` (and the frame
/// recycled) when the tracker asked to stop meanwhile.
fn publish_blocking(exchange: &FrameExchange, frame: Box<DepthFrame>, tracker: &Thread) -> bool {
    let mut frame = frame;
    let backoff = Backoff::new();
    loop {
        match exchange.try_publish(frame) {
            Ok(()) => return true,
            Err(f) => frame = f,
        }
        if exchange.stop_requested() {
            exchange.recycle(frame);
            return false;
        }
        tracker.unpark();
        idle(&backoff);
    }
}

/// Retry `attempt` until it gives something, idling in between; `None` when the tracker asks to
/// stop.
fn wait_for<T>(exchange: &FrameExchange, mut attempt: impl FnMut() -> Option<T>) -> Option<T> {
    let backoff = Backoff::new();
    loop {
        if let Some(t) = attempt() {
            return Some(t);
        }
        if exchange.stop_requested() {
            return None;
        }
        idle(&backoff);
    }
}

/// Spin briefly, then sleep until woken or [`IDLE_WAIT`] passes.
fn idle(backoff: &Backoff) {
    if backoff.is_completed() {
        std::thread::park_timeout(IDLE_WAIT);
    } else {
        backoff.snooze();
    }
}

/// The tracker thread: take, process, recycle, publish, until the exchange is closed and empty.
fn track_loop<P: FrameProcessor + ?Sized>(
    exchange: &FrameExchange,
    processor: &mut P,
    sinks: &mut [&mut dyn PoseSink],
    policy: DropPolicy,
    telemetry: &mut Telemetry,
    capture: &Thread,
    clocks: &StageClocks,
) -> Result<(), SinkError> {
    let backoff = Backoff::new();
    // One report for the whole stream, reset for each frame (fixed capacity: no allocation).
    let mut report = PoseReport::for_frame(&DepthFrame::new(1, 1));
    loop {
        // Read `closed` before taking: a close seen here follows the last publish, so an empty
        // take after it means the stream is done.
        let closed = exchange.is_closed();
        let taken = match policy {
            DropPolicy::LatestWins => exchange.take_newest(),
            DropPolicy::Block => exchange.take_oldest(),
        };
        let Some(frame) = taken else {
            if closed {
                return Ok(());
            }
            idle(&backoff);
            continue;
        };
        backoff.reset();
        capture.unpark();
        let taken_at = Instant::now();
        clocks.enter(Watched::Tracker, taken_at);
        if let Ok(capture_time) = Duration::try_from_secs_f32(frame.capture_ms / 1e3) {
            telemetry.record(Stage::Capture, capture_time);
        }
        if let Some(published_at) = frame.published_at {
            telemetry.record(
                Stage::Queue,
                taken_at.saturating_duration_since(published_at),
            );
        }
        report.reset_for(&frame);
        processor.process(&frame, &mut report);
        let track = telemetry.record_since(Stage::Track, taken_at);
        report.track_ms = (track.as_secs_f64() * 1e3) as f32;
        record_objects(telemetry, &report);
        telemetry.record_frame(report.objects.len(), frame.detections_dropped);
        exchange.recycle(frame);
        capture.unpark();
        let publish_start = Instant::now();
        for sink in sinks.iter_mut() {
            sink.publish(&report)?;
        }
        clocks.leave(Watched::Tracker);
        telemetry.record_since(Stage::Publish, publish_start);
        telemetry.record_since(Stage::Total, taken_at);
        telemetry.set_dropped(exchange.stats().dropped);
    }
}

/// Record the stages inside each object's work (what the processor measured) and the frame's
/// faults. Allocation-free.
fn record_objects(telemetry: &mut Telemetry, report: &PoseReport) {
    let ms = |v: f32| Duration::from_secs_f32(v.max(0.0) * 1e-3);
    for o in &report.objects {
        for stage in StageTimings::STAGES {
            // Refinement runs on keyframes only: a frame without one is no sample of its cost.
            if stage != Stage::Refine || o.refined {
                telemetry.record(stage, ms(o.timings.get(stage)));
            }
        }
        if o.skipped_refinement {
            telemetry.record_skip(Stage::Refine);
        }
    }
    telemetry.record_faults(&report.faults);
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dataset::DatasetError;
    use crate::geometry::Intrinsics;
    use crate::sink::MemorySink;
    use crate::source::{Pacing, ReplaySource, SyntheticSource, test_data};
    use std::sync::Arc;
    use std::sync::atomic::{AtomicU64, Ordering};

    /// A processor that sleeps to simulate load and remembers what it saw.
    struct Sleepy {
        load: Duration,
        seen: Vec<u64>,
        /// The index of the newest frame the source had filled when each frame was processed.
        newest_filled: Option<Arc<AtomicU64>>,
        lag: Vec<u64>,
    }

    impl Sleepy {
        fn new(load: Duration) -> Self {
            Sleepy {
                load,
                seen: Vec::new(),
                newest_filled: None,
                lag: Vec::new(),
            }
        }
    }

    impl FrameProcessor for Sleepy {
        fn process(&mut self, frame: &DepthFrame, report: &mut PoseReport) {
            if let Some(n) = &self.newest_filled {
                self.lag
                    .push(n.load(Ordering::SeqCst).saturating_sub(frame.index));
            }
            self.seen.push(frame.index);
            let t = Instant::now();
            std::thread::sleep(self.load);
            // One object whose filter took the load (the other stages did not run).
            let mut object = crate::report::tests::object(0, frame.index);
            object.timings = StageTimings::default();
            object.timings.add(Stage::Filter, t.elapsed());
            report.push(object);
        }
    }

    /// Wraps a source and records the index of the newest frame it filled.
    struct Watched<S> {
        inner: S,
        newest: Arc<AtomicU64>,
    }

    impl<S: DepthSource> DepthSource for Watched<S> {
        fn intrinsics(&self) -> Intrinsics {
            self.inner.intrinsics()
        }
        fn size(&self) -> (u32, u32) {
            self.inner.size()
        }
        fn fill(&mut self, frame: &mut DepthFrame) -> Result<SourceStatus, SourceError> {
            let r = self.inner.fill(frame);
            if matches!(r, Ok(SourceStatus::Frame)) {
                self.newest.store(frame.index, Ordering::SeqCst);
            }
            r
        }
    }

    /// Frames 0..n of 4×4 pixels at once; a fatal error at `fail_at`, a transient one at
    /// `skip_at`, a panic (a bug in a driver or decoder) at `panic_at`.
    struct Counter {
        n: u64,
        next: u64,
        fail_at: Option<u64>,
        skip_at: Option<u64>,
        panic_at: Option<u64>,
    }

    impl Counter {
        fn new(n: u64) -> Self {
            Counter {
                n,
                next: 0,
                fail_at: None,
                skip_at: None,
                panic_at: None,
            }
        }
    }

    impl DepthSource for Counter {
        fn intrinsics(&self) -> Intrinsics {
            *DepthFrame::new(4, 4).intrinsics()
        }
        fn size(&self) -> (u32, u32) {
            (4, 4)
        }
        fn fill(&mut self, frame: &mut DepthFrame) -> Result<SourceStatus, SourceError> {
            if self.next >= self.n {
                return Ok(SourceStatus::EndOfStream);
            }
            assert!(
                Some(self.next) != self.panic_at,
                "decoder bug at frame {}",
                self.next
            );
            let i = self.next;
            self.next += 1;
            let err = |path: &str| DatasetError::Missing {
                path: path.into(),
                what: "test".into(),
            };
            if Some(i) == self.fail_at {
                return Err(SourceError::Recording(err("lost.json")));
            }
            if Some(i) == self.skip_at {
                return Err(SourceError::BadFrame {
                    frame: i,
                    source: err("bad.png"),
                });
            }
            frame.index = i;
            frame.depth_mm_mut().fill(i as u16);
            Ok(SourceStatus::Frame)
        }
    }

    /// A sink that fails on its `fail_at`-th report.
    struct Failing {
        fail_at: usize,
        seen: usize,
        finished: bool,
    }

    impl PoseSink for Failing {
        fn publish(&mut self, _: &PoseReport) -> Result<(), SinkError> {
            self.seen += 1;
            if self.seen > self.fail_at {
                return Err(SinkError::Io {
                    path: "full.jsonl".into(),
                    source: std::io::Error::other("disk full"),
                });
            }
            Ok(())
        }
        fn finish(&mut self) -> Result<(), SinkError> {
            self.finished = true;
            Ok(())
        }
    }

    fn config(policy: DropPolicy) -> PipelineConfig {
        PipelineConfig {
            queue_frames: 3,
            frame_budget_ms: 33.0,
            drop_policy: policy,
            stall_after_ms: 5000,
        }
    }

    /// A processor that panics on frame `panic_at`.
    struct PanickingProcessor {
        panic_at: u64,
    }

    impl FrameProcessor for PanickingProcessor {
        fn process(&mut self, frame: &DepthFrame, _: &mut PoseReport) {
            assert!(
                frame.index < self.panic_at,
                "tracker bug at frame {}",
                frame.index
            );
        }
    }

    /// Runs `f` on a thread and fails the test if it does not return within 20 s (a hang).
    fn within_20_s<T: Send + 'static>(f: impl FnOnce() -> T + Send + 'static) -> T {
        let (tx, rx) = std::sync::mpsc::channel();
        std::thread::spawn(move || {
            let _ = tx.send(f());
        });
        rx.recv_timeout(Duration::from_secs(20))
            .expect("the pipeline hung")
    }

    /// Run a source that panics on frame `source_panic_at` into a processor that panics on
    /// frame `tracker_panic_at` (within 20 s): the run's error message, and whether the sink was
    /// finished.
    fn panicking_run(
        policy: DropPolicy,
        source_panic_at: u64,
        tracker_panic_at: u64,
    ) -> (String, bool) {
        within_20_s(move || {
            let mut source = Counter::new(u64::MAX);
            source.panic_at = Some(source_panic_at);
            let mut proc = PanickingProcessor {
                panic_at: tracker_panic_at,
            };
            let mut sink = MemorySink::new();
            let r = run(&mut source, &mut proc, &mut [&mut sink], &config(policy));
            (
                r.expect_err("a panic is an error").to_string(),
                sink.is_finished(),
            )
        })
    }

    #[test]
    fn a_panic_in_the_capture_thread_ends_the_run_with_an_error() {
        for policy in [DropPolicy::Block, DropPolicy::LatestWins] {
            let (err, finished) = panicking_run(policy, 5, u64::MAX);
            assert!(
                err.contains("capture thread") && err.contains("decoder bug at frame 5"),
                "{policy:?}: {err}"
            );
            assert!(finished, "{policy:?}: the sinks are finished");
        }
    }

    #[test]
    fn a_panic_in_the_tracker_thread_stops_the_capture_thread() {
        for policy in [DropPolicy::Block, DropPolicy::LatestWins] {
            // An endless source: only the tracker's panic can end this run.
            let (err, finished) = panicking_run(policy, u64::MAX, 3);
            assert!(
                err.contains("tracker thread") && err.contains("tracker bug at frame"),
                "{policy:?}: {err}"
            );
            assert!(finished, "{policy:?}: the sinks are finished");
        }
    }

    #[test]
    fn block_processes_every_replayed_frame_in_order() {
        let root = test_data::dataset("pipeline_block", 12);
        let mut source = ReplaySource::open(&root, "scene_1", Pacing::AsFastAsPossible).unwrap();
        let mut proc = Sleepy::new(Duration::from_millis(5));
        let mut sink = MemorySink::new();
        let summary = run(
            &mut source,
            &mut proc,
            &mut [&mut sink],
            &config(DropPolicy::Block),
        )
        .unwrap();
        std::fs::remove_dir_all(&root).ok();
        assert_eq!(proc.seen, (0..12).collect::<Vec<u64>>());
        assert_eq!(summary.frames_captured, 12);
        assert_eq!(summary.frames_processed, 12);
        assert_eq!(summary.frames_dropped, 0);
        assert_eq!(summary.telemetry.dropped, 0);
        assert!(sink.is_finished());
        let names: Vec<&str> = sink.reports().iter().map(|r| r.name.as_str()).collect();
        assert_eq!(names[0], "scene_1/0000");
        assert_eq!(names[11], "scene_1/0011");
        assert!(sink.reports().iter().all(|r| r.track_ms >= 5.0));
        let stages: Vec<Stage> = summary.telemetry.stages.iter().map(|s| s.stage).collect();
        // Every stage but refinement, which ran on no frame.
        let expected: Vec<Stage> = Stage::ALL
            .into_iter()
            .filter(|&s| s != Stage::Refine)
            .collect();
        assert_eq!(stages, expected);
        assert!(summary.telemetry.stages.iter().all(|s| s.count == 12));
    }

    #[test]
    fn latest_wins_drops_stale_frames_and_processes_the_newest() {
        let root = test_data::dataset("pipeline_latest", 60);
        let newest = Arc::new(AtomicU64::new(0));
        let inner = ReplaySource::open(&root, "scene_1", Pacing::Recorded { fps: 200.0 }).unwrap();
        let mut source = Watched {
            inner,
            newest: newest.clone(),
        };
        // ~5 ms a frame in, 20 ms a frame out: most frames must be dropped.
        let mut proc = Sleepy::new(Duration::from_millis(20));
        proc.newest_filled = Some(newest);
        let mut sink = MemorySink::new();
        let summary = run(
            &mut source,
            &mut proc,
            &mut [&mut sink],
            &config(DropPolicy::LatestWins),
        )
        .unwrap();
        std::fs::remove_dir_all(&root).ok();
        assert_eq!(summary.frames_captured, 60);
        assert!(summary.frames_dropped >= 20, "{summary:?}");
        assert_eq!(
            summary.frames_processed + summary.frames_dropped,
            summary.frames_captured,
            "every frame is processed or counted as dropped"
        );
        assert_eq!(summary.telemetry.dropped, summary.frames_dropped);
        assert_eq!(sink.reports().len() as u64, summary.frames_processed);
        assert!(proc.seen.windows(2).all(|w| w[0] < w[1]), "{:?}", proc.seen);
        assert_eq!(proc.seen.last(), Some(&59), "the end drains to the newest");
        // When a frame is processed, at most the frame being filled is newer; a FIFO would lag
        // by the 3 queued frames once the queue is full. Allow a few late wake-ups on a busy
        // machine.
        let late = proc.lag.iter().filter(|&&l| l > 1).count();
        assert!(late * 5 <= proc.lag.len(), "lags {:?}", proc.lag);
    }

    #[test]
    fn synthetic_source_runs_live_under_latest_wins() {
        let spec = test_data::scene_spec(6);
        let mut source =
            SyntheticSource::new("live", spec, Pacing::Recorded { fps: 60.0 }).unwrap();
        let mut proc = Sleepy::new(Duration::from_millis(1));
        let mut sink = MemorySink::new();
        let summary = run(
            &mut source,
            &mut proc,
            &mut [&mut sink],
            &config(DropPolicy::LatestWins),
        )
        .unwrap();
        assert_eq!(summary.frames_captured, 6);
        assert_eq!(
            summary.frames_processed + summary.frames_dropped,
            summary.frames_captured
        );
        assert_eq!(proc.seen.last(), Some(&5));
        assert!(sink.reports().iter().all(|r| r.name.starts_with("live/")));
    }

    /// A source that takes `stall` to read frame `stall_at`, as a camera whose driver hangs.
    struct Stalling {
        inner: Counter,
        stall_at: u64,
        stall: Duration,
    }

    impl DepthSource for Stalling {
        fn intrinsics(&self) -> Intrinsics {
            self.inner.intrinsics()
        }
        fn size(&self) -> (u32, u32) {
            self.inner.size()
        }
        fn fill(&mut self, frame: &mut DepthFrame) -> Result<SourceStatus, SourceError> {
            if self.inner.next == self.stall_at {
                std::thread::sleep(self.stall);
            }
            self.inner.fill(frame)
        }
    }

    #[test]
    fn the_watchdog_reports_a_source_or_a_tracker_stuck_in_one_call() {
        let watched = PipelineConfig {
            stall_after_ms: 150,
            ..config(DropPolicy::Block)
        };
        // The source hangs 600 ms on one frame; the tracker is quick.
        let mut source = Stalling {
            inner: Counter::new(6),
            stall_at: 3,
            stall: Duration::from_millis(600),
        };
        let mut proc = Sleepy::new(Duration::ZERO);
        let s = run(&mut source, &mut proc, &mut [], &watched).unwrap();
        assert_eq!(s.frames_processed, 6, "the run goes on after the stall");
        assert_eq!(
            (s.stalls.capture, s.stalls.tracker),
            (1, 0),
            "{:?}",
            s.stalls
        );
        assert!((0.55..5.0).contains(&s.stalls.longest_s), "{:?}", s.stalls);

        // The tracker takes 400 ms on each of 3 frames: each is reported; the source, waiting
        // for room meanwhile, is not.
        let mut proc = Sleepy::new(Duration::from_millis(400));
        let s = run(&mut Counter::new(3), &mut proc, &mut [], &watched).unwrap();
        assert_eq!(
            (s.stalls.capture, s.stalls.tracker),
            (0, 3),
            "{:?}",
            s.stalls
        );

        // Switched off: nothing is watched.
        let off = PipelineConfig {
            stall_after_ms: 0,
            ..watched
        };
        let mut proc = Sleepy::new(Duration::from_millis(100));
        let s = run(&mut Counter::new(2), &mut proc, &mut [], &off).unwrap();
        assert_eq!(s.stalls, StallCounts::default());
    }

    #[test]
    fn a_transient_error_skips_the_frame_and_goes_on() {
        let mut source = Counter::new(6);
        source.skip_at = Some(2);
        let mut proc = Sleepy::new(Duration::ZERO);
        let summary = run(&mut source, &mut proc, &mut [], &config(DropPolicy::Block)).unwrap();
        assert_eq!(proc.seen, vec![0, 1, 3, 4, 5]);
        assert_eq!(summary.frames_skipped, 1);
        let first = summary.first_skip.unwrap();
        assert!(
            first.contains("frame 2") && first.contains("bad.png"),
            "{first}"
        );
    }

    #[test]
    fn a_corrupt_replayed_frame_is_skipped_and_named() {
        let root = test_data::dataset("pipeline_corrupt", 5);
        let bad = root.join("scene_1").join("0002_depth.png");
        let bytes = std::fs::read(&bad).unwrap();
        std::fs::write(&bad, &bytes[..bytes.len() / 3]).unwrap();
        let mut source = ReplaySource::open(&root, "scene_1", Pacing::AsFastAsPossible).unwrap();
        let mut proc = Sleepy::new(Duration::ZERO);
        let summary = run(&mut source, &mut proc, &mut [], &config(DropPolicy::Block)).unwrap();
        std::fs::remove_dir_all(&root).ok();
        assert_eq!(proc.seen, vec![0, 1, 3, 4]);
        assert_eq!((summary.frames_captured, summary.frames_skipped), (4, 1));
        let first = summary.first_skip.unwrap();
        assert!(first.contains(&bad.display().to_string()), "{first}");
    }

    #[test]
    fn the_pacing_corrections_reach_the_summary() {
        // A timestamp 10^300 s on: a clock jump, released at once and counted.
        let root = test_data::dataset("pipeline_clock_jump", 4);
        let path = root.join("scene_1").join("annotations.json");
        let mut frames: Vec<serde_json::Value> =
            serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
        frames[2]["timestamp_s"] = 1e300.into();
        std::fs::write(&path, serde_json::to_string(&frames).unwrap()).unwrap();
        let pacing = Pacing::Recorded { fps: 30.0 };
        let mut source = ReplaySource::open(&root, "scene_1", pacing).unwrap();
        let mut proc = Sleepy::new(Duration::ZERO);
        let start = Instant::now();
        let summary = run(&mut source, &mut proc, &mut [], &config(DropPolicy::Block)).unwrap();
        std::fs::remove_dir_all(&root).ok();
        assert!(
            start.elapsed() < Duration::from_secs(5),
            "{:?}",
            start.elapsed()
        );
        assert_eq!(summary.frames_processed, 4);
        // Into 10^300 and back out of it.
        assert_eq!(summary.pacing.clock_jumps, 2, "{:?}", summary.pacing);
        assert_eq!(summary.pacing.bad_timestamps, 0);
    }

    #[test]
    fn a_fatal_source_error_ends_the_run_after_the_frames_before_it() {
        let mut source = Counter::new(100);
        source.fail_at = Some(4);
        let mut proc = Sleepy::new(Duration::ZERO);
        let mut sink = MemorySink::new();
        let err = run(
            &mut source,
            &mut proc,
            &mut [&mut sink],
            &config(DropPolicy::Block),
        )
        .unwrap_err();
        assert!(matches!(err, PipelineError::Source(_)), "{err}");
        assert!(err.to_string().contains("lost.json"), "{err}");
        assert_eq!(proc.seen, vec![0, 1, 2, 3]);
        assert_eq!(sink.reports().len(), 4);
        assert!(sink.is_finished());
    }

    #[test]
    fn a_sink_error_stops_both_threads() {
        // An endless source under Block: only the stop request can end the capture thread.
        let mut source = Counter::new(u64::MAX);
        let mut proc = Sleepy::new(Duration::ZERO);
        let mut failing = Failing {
            fail_at: 3,
            seen: 0,
            finished: false,
        };
        let mut memory = MemorySink::new();
        let err = run(
            &mut source,
            &mut proc,
            &mut [&mut memory, &mut failing],
            &config(DropPolicy::Block),
        )
        .unwrap_err();
        assert!(matches!(err, PipelineError::Sink(_)), "{err}");
        assert!(err.to_string().contains("disk full"), "{err}");
        assert_eq!(proc.seen, vec![0, 1, 2, 3]);
        assert!(failing.finished && memory.is_finished());
        assert!(
            source.next < 20,
            "capture stopped after {} frames",
            source.next
        );
    }

    /// Processes like [`Sleepy`] and sets `stop` once it has seen frame `stop_after` or a later
    /// one (latest wins may drop that very frame): a user's Ctrl-C in the middle of a stream.
    struct StopAfter<'a> {
        inner: Sleepy,
        stop_after: u64,
        stop: &'a AtomicBool,
    }

    impl FrameProcessor for StopAfter<'_> {
        fn process(&mut self, frame: &DepthFrame, report: &mut PoseReport) {
            self.inner.process(frame, report);
            if frame.index >= self.stop_after {
                self.stop.store(true, Ordering::SeqCst);
            }
        }
    }

    #[test]
    fn a_stop_request_ends_the_run_with_every_captured_frame_published() {
        for policy in [DropPolicy::Block, DropPolicy::LatestWins] {
            let stop = AtomicBool::new(false);
            let mut source = Counter::new(u64::MAX);
            let mut proc = StopAfter {
                inner: Sleepy::new(Duration::from_millis(1)),
                stop_after: 10,
                stop: &stop,
            };
            let mut sink = MemorySink::new();
            let summary = run_until(
                &mut source,
                &mut proc,
                &mut [&mut sink],
                &config(policy),
                &stop,
            )
            .unwrap();
            assert!(summary.interrupted, "{policy:?}");
            assert!(sink.is_finished());
            let seen = &proc.inner.seen;
            // Capture ends within a queue's worth of frames of the request.
            let after = seen.iter().filter(|&&i| i >= 10).count();
            assert!((1..=5).contains(&after), "{policy:?}: {seen:?}");
            // Nothing captured is lost: every frame not dropped (latest wins) was processed
            // and published, in order.
            assert_eq!(
                summary.frames_captured,
                summary.frames_processed + summary.frames_dropped,
                "{policy:?}"
            );
            assert_eq!(sink.reports().len() as u64, summary.frames_processed);
            assert!(seen.windows(2).all(|w| w[0] < w[1]), "{policy:?}: {seen:?}");
        }
        // The process-wide request is not set by any of this.
        assert!(!stop_requested());
    }
}
