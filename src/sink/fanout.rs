//! Several sinks at once (e.g. the prediction file and the robot's UDP port).

use super::{PoseReport, PoseSink, SinkError};

/// Publishes every report to each of its sinks, in the order given.
pub struct FanOut {
    sinks: Vec<Box<dyn PoseSink>>,
}

impl FanOut {
    /// Publish to `sinks`, first to last.
    pub fn new(sinks: Vec<Box<dyn PoseSink>>) -> Self {
        FanOut { sinks }
    }

    /// How many sinks it feeds.
    pub fn len(&self) -> usize {
        self.sinks.len()
    }

    /// Whether it feeds none.
    pub fn is_empty(&self) -> bool {
        self.sinks.is_empty()
    }
}

impl PoseSink for FanOut {
    /// Allocation-free itself (each sink says what it does); called once per frame on the
    /// tracker thread. Stops at the first sink that fails and returns its error (the pipeline
    /// stops on it anyway).
    fn publish(&mut self, out: &PoseReport) -> Result<(), SinkError> {
        for sink in &mut self.sinks {
            sink.publish(out)?;
        }
        Ok(())
    }

    /// Finishes every sink, even after one fails, so each file is flushed that can be; returns
    /// the first error.
    fn finish(&mut self) -> Result<(), SinkError> {
        let mut first = Ok(());
        for sink in &mut self.sinks {
            let r = sink.finish();
            if first.is_ok() {
                first = r;
            }
        }
        first
    }

    fn notes(&self, out: &mut Vec<String>) {
        for sink in &self.sinks {
            sink.notes(out);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::report::tests::report;
    use std::path::PathBuf;
    use std::sync::{Arc, Mutex};

    /// Records `(sink id, frame or u64::MAX for finish)`; fails on `fail_at`.
    struct Log {
        id: u8,
        fail_at: Option<u64>,
        seen: Arc<Mutex<Vec<(u8, u64)>>>,
    }

    impl PoseSink for Log {
        fn publish(&mut self, out: &PoseReport) -> Result<(), SinkError> {
            self.seen.lock().unwrap().push((self.id, out.frame_index));
            if self.fail_at == Some(out.frame_index) {
                return Err(SinkError::Unrepresentable {
                    path: PathBuf::from(format!("sink{}", self.id)),
                    frame: out.frame_index,
                    what: "test",
                });
            }
            Ok(())
        }

        fn finish(&mut self) -> Result<(), SinkError> {
            self.seen.lock().unwrap().push((self.id, u64::MAX));
            if self.fail_at.is_some() {
                return Err(SinkError::Spec {
                    spec: format!("sink{}", self.id),
                    why: "finish".to_string(),
                });
            }
            Ok(())
        }
    }

    #[test]
    fn publishes_in_order_and_stops_at_the_first_error() {
        let seen = Arc::new(Mutex::new(Vec::new()));
        let log = |id, fail_at| -> Box<dyn PoseSink> {
            Box::new(Log {
                id,
                fail_at,
                seen: seen.clone(),
            })
        };
        let mut fan = FanOut::new(vec![log(0, None), log(1, Some(1)), log(2, None)]);
        assert_eq!(fan.len(), 3);
        fan.publish(&report(0, &[1])).unwrap();
        let err = fan.publish(&report(1, &[1])).unwrap_err();
        assert!(err.to_string().starts_with("sink1: frame 1"), "{err}");
        let err = fan.finish().unwrap_err();
        assert!(err.to_string().contains("sink1"), "{err}");
        let m = u64::MAX;
        assert_eq!(
            *seen.lock().unwrap(),
            vec![
                (0, 0),
                (1, 0),
                (2, 0),
                (0, 1),
                (1, 1),
                (0, m),
                (1, m),
                (2, m)
            ]
        );
        assert!(FanOut::new(Vec::new()).is_empty());
    }
}
