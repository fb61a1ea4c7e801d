//! Detections that arrive while the stream runs, matched to the depth frames as they are
//! captured: what the live inputs ([`super::udp`], [`super::ros2`]) share.
//!
//! A receiving thread (a socket's, Zenoh's) checks each message and pushes it into an
//! [`Inbox`]; it never blocks: when the queue is full the message is dropped and counted as
//! late. The capture thread, once a frame is captured, [`Arrivals::take`]s what has arrived for
//! it and never waits: the message with the frame's index, or else the one whose time is
//! nearest the frame's within a tolerance (half a frame interval, [`tolerance_s`]). Messages
//! for earlier frames are dropped then (late), and at most the queue's capacity wait; the
//! oldest go first.

use crate::frame::{DepthFrame, NO_DETECTION};
use crossbeam::channel::{Receiver, Sender, TrySendError};
use std::collections::VecDeque;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};

/// A message that is matched to a depth frame.
pub trait Arrival {
    /// The index of the depth frame it is for, when the sender numbers the frames.
    fn frame(&self) -> Option<u64>;
    /// The time of the image it is for, seconds, on the clock the frames are matched on.
    fn time_s(&self) -> Option<f64>;
}

/// Counts the receiving side keeps.
#[derive(Debug, Default)]
struct Shared {
    invalid: AtomicU64,
    overflow: AtomicU64,
}

/// The receiving side of a queue of arrivals. Cheap to clone; never blocks.
#[derive(Debug)]
pub struct Inbox<T> {
    tx: Sender<T>,
    shared: Arc<Shared>,
}

impl<T> Clone for Inbox<T> {
    fn clone(&self) -> Self {
        Inbox {
            tx: self.tx.clone(),
            shared: self.shared.clone(),
        }
    }
}

impl<T> Inbox<T> {
    /// Queue `item`; a full queue drops it (counted late). Whether the capture side is still
    /// there to take it.
    pub fn push(&self, item: T) -> bool {
        match self.tx.try_send(item) {
            Ok(()) => true,
            Err(TrySendError::Full(_)) => {
                self.shared.overflow.fetch_add(1, Ordering::Relaxed);
                true
            }
            Err(TrySendError::Disconnected(_)) => false,
        }
    }

    /// Count a message that was not valid.
    pub fn invalid(&self) {
        self.shared.invalid.fetch_add(1, Ordering::Relaxed);
    }
}

/// The capture side of a queue of arrivals: what has arrived and waits for its frame.
#[derive(Debug)]
pub struct Arrivals<T> {
    rx: Receiver<T>,
    pending: VecDeque<T>,
    capacity: usize,
    late: u64,
    shared: Arc<Shared>,
}

/// A queue of at most `capacity` arrivals in flight and as many waiting (at least 1 each).
pub fn queue<T>(capacity: usize) -> (Inbox<T>, Arrivals<T>) {
    let capacity = capacity.max(1);
    let (tx, rx) = crossbeam::channel::bounded(capacity);
    let shared = Arc::new(Shared::default());
    (
        Inbox {
            tx,
            shared: shared.clone(),
        },
        Arrivals {
            rx,
            pending: VecDeque::with_capacity(capacity),
            capacity,
            late: 0,
            shared,
        },
    )
}

impl<T: Arrival> Arrivals<T> {
    /// What has arrived for the frame `index` taken at `time_s`, if anything: the arrival with
    /// that frame index, or else the one nearest `time_s` within `tolerance_s`. Arrivals of
    /// earlier frames are dropped first (counted late). Never waits; allocation-free (the
    /// queues are sized at construction).
    pub fn take(&mut self, index: u64, time_s: f64, tolerance_s: f64) -> Option<T> {
        while let Ok(item) = self.rx.try_recv() {
            if self.pending.len() == self.capacity {
                self.pending.pop_front();
                self.late += 1;
            }
            self.pending.push_back(item);
        }
        let earlier = |a: &T| match (a.frame(), a.time_s()) {
            (Some(f), _) => f < index,
            (None, Some(t)) => t < time_s - tolerance_s,
            (None, None) => true,
        };
        let before = self.pending.len();
        self.pending.retain(|a| !earlier(a));
        self.late += (before - self.pending.len()) as u64;
        let by_frame = self.pending.iter().position(|a| a.frame() == Some(index));
        let by_time = || {
            let off = |a: &T| match (a.frame(), a.time_s()) {
                (None, Some(t)) if (t - time_s).abs() <= tolerance_s => Some((t - time_s).abs()),
                _ => None,
            };
            (0..self.pending.len())
                .filter_map(|i| Some((i, off(&self.pending[i])?)))
                .min_by(|a, b| a.1.total_cmp(&b.1))
                .map(|(i, _)| i)
        };
        let at = by_frame.or_else(by_time)?;
        self.pending.remove(at)
    }

    /// Arrivals dropped unmatched: after their frame, pushed out of the waiting queue, or
    /// refused by a full queue.
    pub fn late(&self) -> u64 {
        self.late + self.shared.overflow.load(Ordering::Relaxed)
    }

    /// Messages the receiving side found invalid.
    pub fn invalid(&self) -> u64 {
        self.shared.invalid.load(Ordering::Relaxed)
    }

    /// Arrivals received and not yet looked at by [`Arrivals::take`].
    pub fn in_flight(&self) -> usize {
        self.rx.len()
    }
}

/// How far an arrival's time may be from its frame's: half the nominal frame interval at
/// `rate_hz` (30 Hz when the source does not say, or says something that is not a rate).
pub fn tolerance_s(rate_hz: Option<f32>) -> f64 {
    let rate = rate_hz
        .filter(|r| r.is_finite() && *r > 0.0)
        .unwrap_or(30.0);
    0.5 / f64::from(rate)
}

/// Leave `frame` without detections: none listed, none in its mask. Allocation-free.
pub fn clear_detections(frame: &mut DepthFrame) {
    frame.reset_detections();
    frame.detection_mask_mut().fill(NO_DETECTION);
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::geometry::Intrinsics;
    use crate::source::{DepthSource, SourceError, SourceStatus};

    /// 4×2 frames, index i at `t0_s` + i / 30 s (30 Hz unsaid), released one by one.
    pub(crate) struct Frames {
        next: u64,
        t0_s: f64,
    }

    impl Frames {
        pub(crate) fn at(t0_s: f64) -> Frames {
            Frames { next: 0, t0_s }
        }
    }

    impl DepthSource for Frames {
        fn intrinsics(&self) -> Intrinsics {
            *DepthFrame::new(4, 2).intrinsics()
        }
        fn fill(&mut self, frame: &mut DepthFrame) -> Result<SourceStatus, SourceError> {
            frame.index = self.next;
            frame.timestamp_s = self.t0_s + self.next as f64 / 30.0;
            self.next += 1;
            Ok(SourceStatus::Frame)
        }
    }

    /// An arrival with a frame index or a time, and a tag to tell it apart.
    #[derive(Debug, PartialEq)]
    struct A(Option<u64>, Option<f64>, u32);
    impl Arrival for A {
        fn frame(&self) -> Option<u64> {
            self.0
        }
        fn time_s(&self) -> Option<f64> {
            self.1
        }
    }

    #[test]
    fn frames_take_their_index_or_the_nearest_time_and_earlier_ones_are_late() {
        let (inbox, mut arrivals) = queue(4);
        let tol = tolerance_s(Some(10.0));
        assert_eq!(tol, 0.05);
        assert!(inbox.push(A(Some(1), None, 0)));
        assert!(inbox.push(A(None, Some(0.29), 1)));
        assert!(inbox.push(A(None, Some(0.32), 2)));
        assert!(inbox.push(A(Some(0), None, 3)));
        // A fifth does not fit the queue: refused and counted.
        assert!(inbox.push(A(None, Some(9.0), 4)));
        assert_eq!(arrivals.late(), 1);
        assert_eq!(arrivals.in_flight(), 4);
        assert_eq!(arrivals.take(1, 0.1, tol), Some(A(Some(1), None, 0)));
        // Frame 0's arrival is now late.
        assert_eq!(arrivals.late(), 2);
        // Of two times within the tolerance, the nearer one.
        assert_eq!(arrivals.take(3, 0.31, tol), Some(A(None, Some(0.32), 2)));
        assert_eq!(arrivals.take(4, 0.4, tol), None, "0.29 is behind 0.4: late");
        assert_eq!(arrivals.late(), 3);
        inbox.invalid();
        assert_eq!(arrivals.invalid(), 1);
        drop(arrivals);
        assert!(!inbox.push(A(None, None, 5)), "the capture side is gone");
        assert_eq!(tolerance_s(None), tolerance_s(Some(f32::NAN)));
    }
}
