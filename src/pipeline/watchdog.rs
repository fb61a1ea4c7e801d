//! The pipeline's watchdog: a thread that reports a stage stuck inside one call.
//!
//! Each stage marks when it enters its work and clears the mark when it leaves: the capture
//! thread around the source's `fill`, the tracker thread around the processor and the sinks.
//! Waiting for the other side (an empty or full exchange) is not work, so a tracker waiting for a
//! silent camera is no stall of the tracker, and the camera's `fill` that does not return is one
//! of the capture stage. A stage inside one call for longer than `stall_after` is reported once
//! (on stderr, as it happens, and counted in [`StallCounts`]); when it returns, the report says
//! how long it took. The watchdog only reports: a driver blocked in the kernel cannot be
//! cancelled from here, and the pipeline's own timeouts ([`crate::source::DepthSource`]'s
//! reconnects, the stop request) end a run.
//!
//! Cost on the stages: one clock read they already take and two relaxed atomic stores a frame.

use serde::{Deserialize, Serialize};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::{Duration, Instant};

/// The stages the watchdog watches.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Watched {
    /// The capture thread inside the source's `fill`.
    Capture,
    /// The tracker thread inside the processor or a sink.
    Tracker,
}

impl Watched {
    const ALL: [Watched; 2] = [Watched::Capture, Watched::Tracker];

    fn describe(self) -> &'static str {
        match self {
            Watched::Capture => "capture stage (the depth source)",
            Watched::Tracker => "tracker stage (the tracker and the sinks)",
        }
    }
}

/// What the watchdog saw during a run.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StallCounts {
    /// Calls of the source that took longer than the stall limit.
    pub capture: u64,
    /// Frames whose processing and publishing took longer than the stall limit.
    pub tracker: u64,
    /// The longest single call of any stage that was reported, seconds.
    pub longest_s: f64,
}

/// When each stage entered its current call: microseconds since the watchdog started, plus one
/// (0: the stage is not inside a call).
#[derive(Debug)]
pub struct StageClocks {
    start: Instant,
    busy_since: [AtomicU64; 2],
    done: AtomicBool,
}

impl StageClocks {
    pub fn new() -> Self {
        StageClocks {
            start: Instant::now(),
            busy_since: [AtomicU64::new(0), AtomicU64::new(0)],
            done: AtomicBool::new(false),
        }
    }

    /// `stage` enters a call at `now`.
    pub fn enter(&self, stage: Watched, now: Instant) {
        let us = now.saturating_duration_since(self.start).as_micros() as u64;
        self.busy_since[stage as usize].store(us + 1, Ordering::Relaxed);
    }

    /// `stage` left its call.
    pub fn leave(&self, stage: Watched) {
        self.busy_since[stage as usize].store(0, Ordering::Relaxed);
    }

    /// The run is over: [`watch`] returns at its next look.
    pub fn finish(&self) {
        self.done.store(true, Ordering::SeqCst);
    }

    fn since(&self, stage: Watched) -> Option<Instant> {
        match self.busy_since[stage as usize].load(Ordering::Relaxed) {
            0 => None,
            us => Some(self.start + Duration::from_micros(us - 1)),
        }
    }
}

impl Default for StageClocks {
    fn default() -> Self {
        Self::new()
    }
}

/// What the watchdog thread remembers of one stage: the call it reported, by its start.
#[derive(Debug, Clone, Copy, Default)]
struct Reported {
    call: Option<Instant>,
}

/// The watchdog thread's loop: look at `clocks` every quarter of `stall_after` (at most every
/// 250 ms, woken early by an unpark) until [`StageClocks::finish`]; report each call that
/// overstays once, and its end. Returns the counts.
pub fn watch(clocks: &StageClocks, stall_after: Duration) -> StallCounts {
    let mut counts = StallCounts::default();
    let mut reported = [Reported::default(); 2];
    let look = (stall_after / 4).clamp(Duration::from_millis(1), Duration::from_millis(250));
    loop {
        let finished = clocks.done.load(Ordering::SeqCst);
        let now = Instant::now();
        for stage in Watched::ALL {
            let r = &mut reported[stage as usize];
            let since = clocks.since(stage);
            if let Some(call) = r.call
                && since != Some(call)
            {
                // The reported call returned (or the run ended inside it).
                let took = now.saturating_duration_since(call).as_secs_f64();
                counts.longest_s = counts.longest_s.max(took);
                if since.is_some() || !finished {
                    eprintln!(
                        "watchdog: the {} went on after {took:.1} s",
                        stage.describe()
                    );
                }
                r.call = None;
            }
            if let Some(call) = since
                && r.call.is_none()
                && now.saturating_duration_since(call) >= stall_after
            {
                eprintln!(
                    "watchdog: the {} has been inside one call for {:.1} s",
                    stage.describe(),
                    now.saturating_duration_since(call).as_secs_f64()
                );
                match stage {
                    Watched::Capture => counts.capture += 1,
                    Watched::Tracker => counts.tracker += 1,
                }
                r.call = Some(call);
            }
        }
        if finished {
            for r in reported.iter().filter_map(|r| r.call) {
                counts.longest_s = counts
                    .longest_s
                    .max(now.saturating_duration_since(r).as_secs_f64());
            }
            return counts;
        }
        std::thread::park_timeout(look);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_call_that_overstays_is_reported_once_and_its_end_measured() {
        let clocks = StageClocks::new();
        let counts = std::thread::scope(|s| {
            let w = s.spawn(|| watch(&clocks, Duration::from_millis(40)));
            // Short calls: never a stall.
            for _ in 0..20 {
                clocks.enter(Watched::Tracker, Instant::now());
                std::thread::sleep(Duration::from_millis(2));
                clocks.leave(Watched::Tracker);
            }
            // One long call of the source.
            clocks.enter(Watched::Capture, Instant::now());
            std::thread::sleep(Duration::from_millis(200));
            clocks.leave(Watched::Capture);
            std::thread::sleep(Duration::from_millis(30));
            clocks.finish();
            w.thread().unpark();
            w.join().unwrap()
        });
        assert_eq!((counts.capture, counts.tracker), (1, 0), "{counts:?}");
        assert!(
            (0.19..1.0).contains(&counts.longest_s),
            "the long call took 0.2 s: {counts:?}"
        );
    }

    #[test]
    fn a_stage_still_stuck_when_the_run_ends_is_counted() {
        let clocks = StageClocks::new();
        clocks.enter(Watched::Tracker, Instant::now());
        let counts = std::thread::scope(|s| {
            let w = s.spawn(|| watch(&clocks, Duration::from_millis(10)));
            std::thread::sleep(Duration::from_millis(60));
            clocks.finish();
            w.thread().unpark();
            w.join().unwrap()
        });
        assert_eq!((counts.capture, counts.tracker), (0, 1), "{counts:?}");
        assert!(counts.longest_s >= 0.05, "{counts:?}");
    }
}
