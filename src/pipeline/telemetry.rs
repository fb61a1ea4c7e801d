//! Per-stage timing in fixed memory: counts, p50/p99/max, budget overruns, skipped work.
//!
//! Each [`Stage`] keeps a log-spaced histogram of durations: 8 bins per octave from 128 ns up
//! to about 137 s (240 bins; longer durations land in the last bin, shorter in the first), so a
//! quantile read from it is within `2^(1/16) − 1 ≈ 4.4 %` of a duration that was recorded.
//! The maximum, minimum and sum are exact. All storage is allocated in [`Telemetry::new`];
//! recording never allocates.
//!
//! Real-time fails at the tail, so the report gives p50 and p99 (never a mean alone), the
//! maximum, and how often a stage blew its budget.

pub use crate::report::Stage;
use crate::report::{FrameFaults, StepError};
use serde::{Deserialize, Serialize};
use std::fmt;
use std::time::{Duration, Instant};

/// Histogram bins per octave (a factor 2 of duration).
const BINS_PER_OCTAVE: usize = 8;
/// Octaves covered: 128 ns · 2^30 ≈ 137 s.
const OCTAVES: usize = 30;
const BINS: usize = BINS_PER_OCTAVE * OCTAVES;
/// Lower edge of bin 1, nanoseconds (bin 0 takes everything shorter).
const FIRST_EDGE_NS: f64 = 128.0;

/// One stage's statistics.
#[derive(Debug, Clone, PartialEq)]
struct StageStats {
    bins: [u32; BINS],
    count: u64,
    sum_ns: u64,
    min_ns: u64,
    max_ns: u64,
    budget_ns: Option<u64>,
    overruns: u64,
    skipped: u64,
}

impl StageStats {
    const EMPTY: StageStats = StageStats {
        bins: [0; BINS],
        count: 0,
        sum_ns: 0,
        min_ns: u64::MAX,
        max_ns: 0,
        budget_ns: None,
        overruns: 0,
        skipped: 0,
    };

    /// The duration (ns) below which a fraction `q` of the recorded durations lie, read from
    /// the histogram (the geometric centre of the bin, clamped to the exact min and max).
    fn quantile_ns(&self, q: f64) -> f64 {
        if self.count == 0 {
            return 0.0;
        }
        let rank = ((q * self.count as f64).ceil() as u64).clamp(1, self.count);
        let mut seen = 0u64;
        let mut bin = BINS - 1;
        for (i, &c) in self.bins.iter().enumerate() {
            seen += c as u64;
            if seen >= rank {
                bin = i;
                break;
            }
        }
        let centre = FIRST_EDGE_NS * ((bin as f64 - 0.5) / BINS_PER_OCTAVE as f64).exp2();
        centre.clamp(self.min_ns as f64, self.max_ns as f64)
    }
}

/// Which histogram bin a duration falls in.
fn bin_of(ns: u64) -> usize {
    if (ns as f64) < FIRST_EDGE_NS {
        return 0;
    }
    let octaves = (ns as f64 / FIRST_EDGE_NS).log2();
    ((octaves * BINS_PER_OCTAVE as f64) as usize + 1).min(BINS - 1)
}

/// Per-stage timing statistics of a run, in fixed memory.
#[derive(Debug, Clone, PartialEq)]
pub struct Telemetry {
    stages: Box<[StageStats; Stage::COUNT]>,
    dropped: u64,
    faults: FaultCounts,
    /// Objects reported, summed over the frames (one per track with a pose per frame).
    estimates: u64,
}

/// Faults of a run that did not stop it, summed over the frames' [`FrameFaults`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FaultCounts {
    /// Track steps that failed (the track reported nothing that frame).
    pub step_errors: u64,
    /// Estimates that did not fit a report.
    pub overflow: u64,
    /// Detections the source had but could not keep (over a frame's capacity, or without a
    /// readable mask).
    #[serde(default)]
    pub detections_dropped: u64,
    /// The last failed step: its track id and why.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub last_step_error: Option<(u32, StepError)>,
}

impl Default for Telemetry {
    fn default() -> Self {
        Telemetry::new()
    }
}

impl Telemetry {
    /// Empty statistics with no budgets. The only allocating call.
    pub fn new() -> Self {
        Telemetry {
            stages: Box::new([const { StageStats::EMPTY }; Stage::COUNT]),
            dropped: 0,
            faults: FaultCounts::default(),
            estimates: 0,
        }
    }

    /// Set a stage's time budget: a recorded duration above it counts as an overrun.
    pub fn set_budget(&mut self, stage: Stage, budget: Duration) {
        self.stages[stage as usize].budget_ns = Some(duration_ns(budget));
    }

    /// A stage's budget, if one is set.
    pub fn budget(&self, stage: Stage) -> Option<Duration> {
        self.stages[stage as usize]
            .budget_ns
            .map(Duration::from_nanos)
    }

    /// Record one run of `stage`. Allocation-free; called per stage per frame on the tracker
    /// thread.
    pub fn record(&mut self, stage: Stage, duration: Duration) {
        let ns = duration_ns(duration);
        let s = &mut self.stages[stage as usize];
        s.bins[bin_of(ns)] = s.bins[bin_of(ns)].saturating_add(1);
        s.count += 1;
        s.sum_ns = s.sum_ns.saturating_add(ns);
        s.min_ns = s.min_ns.min(ns);
        s.max_ns = s.max_ns.max(ns);
        if s.budget_ns.is_some_and(|b| ns > b) {
            s.overruns += 1;
        }
    }

    /// Record `stage` as having run from `start` until now; returns the duration.
    /// Allocation-free.
    pub fn record_since(&mut self, stage: Stage, start: Instant) -> Duration {
        let d = start.elapsed();
        self.record(stage, d);
        d
    }

    /// Count one skip of optional work (e.g. refinement left out to stay in budget).
    /// Allocation-free.
    pub fn record_skip(&mut self, stage: Stage) {
        self.stages[stage as usize].skipped += 1;
    }

    /// Add one frame's faults. Allocation-free.
    pub fn record_faults(&mut self, faults: &FrameFaults) {
        self.faults.step_errors += u64::from(faults.step_errors);
        self.faults.overflow += u64::from(faults.overflow);
        if faults.last_step_error.is_some() {
            self.faults.last_step_error = faults.last_step_error;
        }
    }

    /// Count a frame's reported objects and the detections its source dropped.
    pub fn record_frame(&mut self, estimates: usize, detections_dropped: u32) {
        self.estimates += estimates as u64;
        self.faults.detections_dropped += u64::from(detections_dropped);
    }

    /// Objects reported so far, summed over the frames.
    pub fn estimates(&self) -> u64 {
        self.estimates
    }

    /// The faults so far.
    pub fn faults(&self) -> FaultCounts {
        self.faults
    }

    /// Set the number of frames dropped so far (the exchange counts them).
    pub fn set_dropped(&mut self, dropped: u64) {
        self.dropped = dropped;
    }

    /// Add `other`'s recordings to these (to gather several runs in one set of statistics;
    /// the budgets stay these).
    pub fn merge(&mut self, other: &Telemetry) {
        for (s, o) in self.stages.iter_mut().zip(other.stages.iter()) {
            for (b, ob) in s.bins.iter_mut().zip(o.bins.iter()) {
                *b = b.saturating_add(*ob);
            }
            s.count += o.count;
            s.sum_ns = s.sum_ns.saturating_add(o.sum_ns);
            s.min_ns = s.min_ns.min(o.min_ns);
            s.max_ns = s.max_ns.max(o.max_ns);
            s.overruns += o.overruns;
            s.skipped += o.skipped;
        }
        self.dropped += other.dropped;
        self.faults.step_errors += other.faults.step_errors;
        self.faults.overflow += other.faults.overflow;
        self.faults.detections_dropped += other.faults.detections_dropped;
        self.estimates += other.estimates;
        if other.faults.last_step_error.is_some() {
            self.faults.last_step_error = other.faults.last_step_error;
        }
    }

    /// Times `stage` was recorded.
    pub fn count(&self, stage: Stage) -> u64 {
        self.stages[stage as usize].count
    }

    /// The `q`-quantile (`0 < q ≤ 1`) of `stage`'s durations (zero when none).
    pub fn quantile(&self, stage: Stage, q: f64) -> Duration {
        Duration::from_nanos(self.stages[stage as usize].quantile_ns(q).round() as u64)
    }

    /// The longest recorded duration of `stage` (zero when none).
    pub fn max(&self, stage: Stage) -> Duration {
        Duration::from_nanos(self.stages[stage as usize].max_ns)
    }

    /// Recorded durations of `stage` longer than its budget (0 without one).
    pub fn overruns(&self, stage: Stage) -> u64 {
        self.stages[stage as usize].overruns
    }

    /// The statistics so far, for printing or serialising (allocates; not for the hot path).
    pub fn report(&self) -> TelemetryReport {
        let ms = |ns: f64| ns / 1e6;
        let stages = Stage::ALL
            .iter()
            .filter_map(|&stage| {
                let s = &self.stages[stage as usize];
                (s.count > 0 || s.skipped > 0).then(|| StageReport {
                    stage,
                    count: s.count,
                    p50_ms: ms(s.quantile_ns(0.5)),
                    p99_ms: ms(s.quantile_ns(0.99)),
                    max_ms: ms(s.max_ns as f64),
                    mean_ms: if s.count > 0 {
                        ms(s.sum_ns as f64 / s.count as f64)
                    } else {
                        0.0
                    },
                    budget_ms: s.budget_ns.map(|b| ms(b as f64)),
                    overruns: s.overruns,
                    skipped: s.skipped,
                })
            })
            .collect();
        TelemetryReport {
            frames: self.stages[Stage::Total as usize].count,
            dropped: self.dropped,
            estimates: self.estimates,
            faults: self.faults,
            stages,
        }
    }
}

fn duration_ns(d: Duration) -> u64 {
    u64::try_from(d.as_nanos()).unwrap_or(u64::MAX)
}

/// One stage's line of a [`TelemetryReport`]. Times in milliseconds.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StageReport {
    pub stage: Stage,
    pub count: u64,
    pub p50_ms: f64,
    pub p99_ms: f64,
    pub max_ms: f64,
    pub mean_ms: f64,
    /// The stage's budget, if it has one.
    pub budget_ms: Option<f64>,
    /// Runs longer than the budget.
    pub overruns: u64,
    /// Times the stage was skipped to stay in budget.
    pub skipped: u64,
}

/// The statistics of a run: what [`Telemetry::report`] returns. Prints as a table.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TelemetryReport {
    /// Frames processed (times [`Stage::Total`] was recorded).
    pub frames: u64,
    /// Frames dropped by the exchange (latest frame wins).
    pub dropped: u64,
    /// Objects reported, summed over the frames.
    #[serde(default)]
    pub estimates: u64,
    /// Faults that did not stop the run.
    #[serde(default)]
    pub faults: FaultCounts,
    /// The stages that ran or were skipped, in [`Stage::ALL`] order.
    pub stages: Vec<StageReport>,
}

impl fmt::Display for TelemetryReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(
            f,
            "{} frames processed, {} dropped; {} estimates",
            self.frames, self.dropped, self.estimates
        )?;
        let faults = &self.faults;
        if faults.step_errors > 0 || faults.overflow > 0 || faults.detections_dropped > 0 {
            write!(
                f,
                "faults: {} failed track steps, {} estimates over the report's capacity, {} \
                 detections dropped by the source",
                faults.step_errors, faults.overflow, faults.detections_dropped
            )?;
            if let Some((track, error)) = faults.last_step_error {
                write!(f, " (last: track {track}, {error})")?;
            }
            writeln!(f)?;
        }
        writeln!(
            f,
            "{:<11} {:>7} {:>9} {:>9} {:>9} {:>9} {:>9} {:>6} {:>7}",
            "stage", "count", "p50 ms", "p99 ms", "max ms", "mean ms", "budget", "over", "skipped"
        )?;
        for s in &self.stages {
            let budget = s
                .budget_ms
                .map_or_else(|| "-".to_string(), |b| format!("{b:.1}"));
            writeln!(
                f,
                "{:<11} {:>7} {:>9.3} {:>9.3} {:>9.3} {:>9.3} {:>9} {:>6} {:>7}",
                s.stage.name(),
                s.count,
                s.p50_ms,
                s.p99_ms,
                s.max_ms,
                s.mean_ms,
                budget,
                s.overruns,
                s.skipped
            )?;
        }
        Ok(())
    }
}

/// The process's peak resident memory (`VmHWM` of `/proc/self/status`), MiB; `None` where
/// the system does not say.
pub fn peak_rss_mib() -> Option<f64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kib: f64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kib / 1024.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn peak_memory_is_read_on_linux() {
        let m = peak_rss_mib().expect("Linux has /proc/self/status");
        assert!(m > 1.0 && m < 65_536.0, "{m}");
    }

    #[test]
    fn stage_order_matches_the_enum() {
        for (i, s) in Stage::ALL.iter().enumerate() {
            assert_eq!(*s as usize, i);
        }
    }

    #[test]
    fn bins_are_log_spaced_and_clamped() {
        assert_eq!(bin_of(0), 0);
        assert_eq!(bin_of(127), 0);
        assert_eq!(bin_of(128), 1);
        assert_eq!(bin_of(256), 1 + BINS_PER_OCTAVE);
        assert_eq!(bin_of(u64::MAX), BINS - 1);
        // Monotone.
        let mut last = 0;
        for ns in (0..2_000_000u64).step_by(997) {
            let b = bin_of(ns);
            assert!(b >= last);
            last = b;
        }
    }

    #[test]
    fn quantiles_are_within_the_bin_resolution() {
        let mut t = Telemetry::new();
        // 1..=1000 µs, uniform: p50 = 500 µs, p99 = 990 µs.
        for us in 1..=1000u64 {
            t.record(Stage::Encode, Duration::from_micros(us));
        }
        let tol = 2f64.powf(1.0 / 16.0) - 1.0 + 1e-9;
        let p50 = t.quantile(Stage::Encode, 0.5).as_secs_f64();
        let p99 = t.quantile(Stage::Encode, 0.99).as_secs_f64();
        assert!((p50 / 500e-6 - 1.0).abs() <= tol, "p50 {p50}");
        assert!((p99 / 990e-6 - 1.0).abs() <= tol, "p99 {p99}");
        assert_eq!(t.max(Stage::Encode), Duration::from_micros(1000));
        assert_eq!(t.count(Stage::Encode), 1000);
        let r = t.report();
        let e = &r.stages[0];
        assert_eq!(e.stage, Stage::Encode);
        assert!((e.mean_ms - 0.5005).abs() < 1e-9, "{}", e.mean_ms);
    }

    #[test]
    fn a_single_value_is_reported_exactly() {
        let mut t = Telemetry::new();
        t.record(Stage::Crop, Duration::from_micros(1234));
        assert_eq!(t.quantile(Stage::Crop, 0.5), Duration::from_micros(1234));
        assert_eq!(t.quantile(Stage::Crop, 0.99), Duration::from_micros(1234));
    }

    #[test]
    fn overruns_skips_and_drops_are_counted() {
        let mut t = Telemetry::new();
        t.set_budget(Stage::Total, Duration::from_millis(33));
        assert_eq!(t.budget(Stage::Total), Some(Duration::from_millis(33)));
        for ms in [10, 20, 33, 34, 50] {
            t.record(Stage::Total, Duration::from_millis(ms));
        }
        t.record_skip(Stage::Refine);
        t.record_skip(Stage::Refine);
        t.set_dropped(7);
        let mut faults = FrameFaults {
            step_errors: 2,
            ..FrameFaults::default()
        };
        faults.last_step_error = Some((4, StepError::Encoder));
        t.record_faults(&faults);
        t.record_faults(&FrameFaults {
            overflow: 1,
            ..FrameFaults::default()
        });
        let r = t.report();
        assert_eq!(r.faults.step_errors, 2);
        assert_eq!(r.faults.overflow, 1);
        assert_eq!(r.faults.last_step_error, Some((4, StepError::Encoder)));
        assert_eq!(r.frames, 5);
        assert_eq!(r.dropped, 7);
        let names: Vec<Stage> = r.stages.iter().map(|s| s.stage).collect();
        assert_eq!(names, vec![Stage::Refine, Stage::Total]);
        assert_eq!(r.stages[0].skipped, 2);
        assert_eq!(r.stages[0].count, 0);
        assert_eq!(r.stages[1].overruns, 2, "33 ms is within a 33 ms budget");
        assert_eq!(r.stages[1].budget_ms, Some(33.0));
        let table = r.to_string();
        assert!(table.contains("5 frames processed, 7 dropped"), "{table}");
        assert!(
            table.contains("2 failed track steps, 1 estimates over")
                && table.contains("last: track 4, the encoder failed"),
            "{table}"
        );
        assert!(table.lines().any(|l| l.starts_with("total")), "{table}");
        let json = serde_json::to_string(&r).unwrap();
        let back: TelemetryReport = serde_json::from_str(&json).unwrap();
        assert_eq!(back, r);
    }

    #[test]
    fn merged_statistics_are_those_of_all_recordings() {
        let mut a = Telemetry::new();
        let mut b = Telemetry::new();
        for ms in 1..=50u64 {
            a.record(Stage::Total, Duration::from_millis(ms));
        }
        for ms in 51..=100u64 {
            b.record(Stage::Total, Duration::from_millis(ms));
        }
        b.record_skip(Stage::Refine);
        a.merge(&b);
        assert_eq!(a.count(Stage::Total), 100);
        assert_eq!(a.max(Stage::Total), Duration::from_millis(100));
        let p50 = a.quantile(Stage::Total, 0.5).as_secs_f64() * 1e3;
        assert!((45.0..56.0).contains(&p50), "{p50}");
        assert_eq!(
            a.report()
                .stages
                .iter()
                .find(|s| s.stage == Stage::Refine)
                .unwrap()
                .skipped,
            1
        );
    }
}
