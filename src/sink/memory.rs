//! Keep every report in memory (tests, and callers that post-process a run).

use super::{PoseReport, PoseSink, SinkError};

/// Collects the reports it is given. Allocates as reports arrive: not for long live runs.
#[derive(Debug, Clone, Default)]
pub struct MemorySink {
    reports: Vec<PoseReport>,
    finished: bool,
}

impl MemorySink {
    /// An empty sink.
    pub fn new() -> Self {
        MemorySink::default()
    }

    /// The reports so far, in the order they were published.
    pub fn reports(&self) -> &[PoseReport] {
        &self.reports
    }

    /// Whether [`PoseSink::finish`] was called.
    pub fn is_finished(&self) -> bool {
        self.finished
    }
}

impl PoseSink for MemorySink {
    fn publish(&mut self, out: &PoseReport) -> Result<(), SinkError> {
        self.reports.push(out.clone());
        Ok(())
    }

    fn finish(&mut self) -> Result<(), SinkError> {
        self.finished = true;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::report::tests::report;

    #[test]
    fn keeps_reports_in_order() {
        let mut sink = MemorySink::new();
        for i in 0..3 {
            sink.publish(&report(i, &[1])).unwrap();
        }
        assert!(!sink.is_finished());
        sink.finish().unwrap();
        assert!(sink.is_finished());
        let idx: Vec<u64> = sink.reports().iter().map(|r| r.frame_index).collect();
        assert_eq!(idx, vec![0, 1, 2]);
    }
}
