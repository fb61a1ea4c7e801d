//! `FrameExchange`: the lock-free hand-off of preallocated frames from the capture thread to
//! the tracker thread.
//!
//! Every frame is allocated in [`FrameExchange::new`]; afterwards frames only move, as
//! `Box<DepthFrame>`, between two `crossbeam` [`ArrayQueue`]s and the two threads' hands:
//!
//! ```text
//!            acquire / try_acquire                publish / try_publish
//!   free ─────────────────────────► capture ─────────────────────────────► filled
//!    ▲                                                                        │
//!    └──────────── recycle ◄──── tracker ◄──── take_newest / take_oldest ─────┘
//! ```
//!
//! Capacity: `filled` holds up to `capacity` frames, and the exchange owns `capacity + 2`
//! frames in all, one more for each side to hold while it works. So as long as each side holds
//! at most one frame, the capture side always finds a free frame and nothing blocks.
//!
//! Two ways to run it (see [`crate::pipeline::DropPolicy`]):
//! - **latest frame wins** (live sensors): [`publish`](FrameExchange::publish) uses
//!   `force_push`, so a full `filled` queue evicts its oldest frame, which goes back to `free`
//!   and counts as dropped; [`take_newest`](FrameExchange::take_newest) hands out the newest
//!   frame and recycles the older ones (dropped too). The tracker always works on the freshest
//!   data and the capture side never waits.
//! - **block** (offline evaluation): [`try_publish`](FrameExchange::try_publish) fails when
//!   `filled` is full (the capture side waits and retries) and
//!   [`take_oldest`](FrameExchange::take_oldest) hands frames out in order: nothing is dropped.
//!
//! Counters are atomics, readable from either thread at any time ([`FrameExchange::stats`]).

use crate::frame::DepthFrame;
use crossbeam::queue::ArrayQueue;
use serde::{Deserialize, Serialize};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::Instant;

/// Frames counted by a [`FrameExchange`] since it was made.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct ExchangeStats {
    /// Frames the capture side published.
    pub published: u64,
    /// Frames handed to the tracker side.
    pub taken: u64,
    /// Published frames that were recycled without reaching the tracker (latest frame wins).
    pub dropped: u64,
}

/// Preallocated frames and the two queues that move them between the capture and tracker
/// threads. Share it by reference (`&FrameExchange` is `Send + Sync`).
pub struct FrameExchange {
    free: ArrayQueue<Box<DepthFrame>>,
    filled: ArrayQueue<Box<DepthFrame>>,
    width: u32,
    height: u32,
    frames: usize,
    published: AtomicU64,
    taken: AtomicU64,
    dropped: AtomicU64,
    /// Set by the capture side after its last publish: no more frames will come.
    closed: AtomicBool,
    /// Set by the tracker side when it stops early: the capture side should stop too.
    stop: AtomicBool,
}

impl FrameExchange {
    /// An exchange whose `filled` queue holds up to `capacity` frames (at least 1), with
    /// `capacity + 2` frames of `width × height` pixels allocated now. The only allocating call.
    pub fn new(capacity: usize, width: u32, height: u32) -> Self {
        let capacity = capacity.max(1);
        let frames = capacity + 2;
        let free = ArrayQueue::new(frames);
        for _ in 0..frames {
            // Cannot fail: the queue was made with room for exactly `frames`.
            let _ = free.push(Box::new(DepthFrame::new(width, height)));
        }
        FrameExchange {
            free,
            filled: ArrayQueue::new(capacity),
            width,
            height,
            frames,
            published: AtomicU64::new(0),
            taken: AtomicU64::new(0),
            dropped: AtomicU64::new(0),
            closed: AtomicBool::new(false),
            stop: AtomicBool::new(false),
        }
    }

    /// Frame size, pixels.
    pub fn size(&self) -> (u32, u32) {
        (self.width, self.height)
    }

    /// Number of frames the exchange owns (`capacity + 2`).
    pub fn frame_count(&self) -> usize {
        self.frames
    }

    /// Capacity of the `filled` queue.
    pub fn capacity(&self) -> usize {
        self.filled.capacity()
    }

    /// Capture side: a frame to fill, the free one if there is one, else the oldest published
    /// frame not yet taken (counted as dropped: the latest frame wins). `None` only when every
    /// frame is held by a caller. Allocation-free; called once per frame on the capture thread.
    pub fn acquire(&self) -> Option<Box<DepthFrame>> {
        if let Some(frame) = self.free.pop() {
            return Some(frame);
        }
        let stale = self.filled.pop()?;
        self.dropped.fetch_add(1, Ordering::Relaxed);
        Some(stale)
    }

    /// Capture side: a free frame, never a published one (for [`crate::pipeline::DropPolicy::Block`]).
    /// `None` when none is free. Allocation-free; called once per frame on the capture thread.
    pub fn try_acquire(&self) -> Option<Box<DepthFrame>> {
        self.free.pop()
    }

    /// Capture side: publish a filled frame. If `filled` is full its oldest frame is evicted,
    /// recycled and counted as dropped. Allocation-free; called once per frame on the capture
    /// thread.
    pub fn publish(&self, mut frame: Box<DepthFrame>) {
        frame.published_at = Some(Instant::now());
        self.published.fetch_add(1, Ordering::Relaxed);
        if let Some(evicted) = self.filled.force_push(frame) {
            self.dropped.fetch_add(1, Ordering::Relaxed);
            self.give_back(evicted);
        }
    }

    /// Capture side: publish a filled frame unless `filled` is full, in which case the frame
    /// comes back (wait for the tracker and retry; nothing is dropped). Allocation-free.
    ///
    /// # Errors
    /// The frame itself, when `filled` is full.
    pub fn try_publish(&self, mut frame: Box<DepthFrame>) -> Result<(), Box<DepthFrame>> {
        frame.published_at = Some(Instant::now());
        self.filled.push(frame)?;
        self.published.fetch_add(1, Ordering::Relaxed);
        Ok(())
    }

    /// Tracker side: the newest published frame; older published frames are recycled and
    /// counted as dropped. `None` when nothing is published. Allocation-free; called once per
    /// frame on the tracker thread.
    pub fn take_newest(&self) -> Option<Box<DepthFrame>> {
        let mut newest = self.filled.pop()?;
        while let Some(newer) = self.filled.pop() {
            self.dropped.fetch_add(1, Ordering::Relaxed);
            self.give_back(std::mem::replace(&mut newest, newer));
        }
        self.taken.fetch_add(1, Ordering::Relaxed);
        Some(newest)
    }

    /// Tracker side: the oldest published frame (frames in order, for
    /// [`crate::pipeline::DropPolicy::Block`]). Allocation-free; called once per frame on the
    /// tracker thread.
    pub fn take_oldest(&self) -> Option<Box<DepthFrame>> {
        let frame = self.filled.pop()?;
        self.taken.fetch_add(1, Ordering::Relaxed);
        Some(frame)
    }

    /// Either side: return a frame that is done with (processed, or acquired and not used).
    /// Allocation-free.
    pub fn recycle(&self, frame: Box<DepthFrame>) {
        self.give_back(frame);
    }

    /// Put a frame on the free queue. Frames come only from this exchange, so there is room:
    /// the queue holds all of them.
    fn give_back(&self, frame: Box<DepthFrame>) {
        let _ = self.free.push(frame);
    }

    /// Capture side: no more frames will be published (end of stream or a lost source).
    pub fn close(&self) {
        self.closed.store(true, Ordering::Release);
    }

    /// Whether the capture side has closed the exchange. Frames published before
    /// [`FrameExchange::close`] are visible to a take that follows a `true` from here.
    pub fn is_closed(&self) -> bool {
        self.closed.load(Ordering::Acquire)
    }

    /// Tracker side: ask the capture side to stop (the tracker side failed).
    pub fn request_stop(&self) {
        self.stop.store(true, Ordering::Release);
    }

    /// Whether the tracker side asked the capture side to stop.
    pub fn stop_requested(&self) -> bool {
        self.stop.load(Ordering::Acquire)
    }

    /// The counters so far.
    pub fn stats(&self) -> ExchangeStats {
        ExchangeStats {
            published: self.published.load(Ordering::Relaxed),
            taken: self.taken.load(Ordering::Relaxed),
            dropped: self.dropped.load(Ordering::Relaxed),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn fill(ex: &FrameExchange, index: u64) -> Box<DepthFrame> {
        let mut f = ex.acquire().expect("a frame");
        f.index = index;
        f
    }

    #[test]
    fn owns_capacity_plus_two_frames() {
        let ex = FrameExchange::new(3, 4, 2);
        assert_eq!(ex.frame_count(), 5);
        assert_eq!(ex.capacity(), 3);
        let held: Vec<_> = (0..5).map(|_| ex.try_acquire().unwrap()).collect();
        assert!(ex.try_acquire().is_none());
        assert!(ex.acquire().is_none(), "nothing published to reclaim");
        assert!(held.iter().all(|f| f.pixel_count() == 8));
    }

    #[test]
    fn latest_wins_evicts_and_takes_the_newest() {
        let ex = FrameExchange::new(2, 2, 2);
        for i in 0..5 {
            ex.publish(fill(&ex, i));
        }
        // filled holds 2: frames 0, 1, 2 were evicted by force_push.
        assert_eq!(ex.stats().dropped, 3);
        let f = ex.take_newest().unwrap();
        assert_eq!(f.index, 4);
        assert_eq!(
            ex.stats(),
            ExchangeStats {
                published: 5,
                taken: 1,
                dropped: 4
            }
        );
        ex.recycle(f);
        assert!(ex.take_newest().is_none());
        // Every frame is back on the free queue.
        let all: Vec<_> = (0..4).map(|_| ex.try_acquire().unwrap()).collect();
        assert_eq!(all.len(), ex.frame_count());
    }

    #[test]
    fn acquire_reclaims_the_oldest_published_frame_when_none_is_free() {
        let ex = FrameExchange::new(1, 1, 1);
        // A consumer that holds two frames breaks the one-each rule; the capture side still
        // gets a frame by reclaiming the stale published one.
        let a = ex.try_acquire().unwrap();
        let b = ex.try_acquire().unwrap();
        ex.publish(fill(&ex, 9));
        let f = ex.acquire().expect("reclaimed");
        assert_eq!(f.index, 9);
        assert_eq!(ex.stats().dropped, 1);
        for x in [a, b, f] {
            ex.recycle(x);
        }
    }

    #[test]
    fn block_mode_keeps_order_and_drops_nothing() {
        let ex = FrameExchange::new(2, 1, 1);
        let mut next = 0;
        let mut seen = Vec::new();
        while seen.len() < 10 {
            // Publish until `filled` is full, then take one.
            loop {
                let mut f = ex.try_acquire().expect("4 frames, at most 2 filled");
                f.index = next;
                match ex.try_publish(f) {
                    Ok(()) => next += 1,
                    Err(f) => {
                        ex.recycle(f);
                        break;
                    }
                }
            }
            let f = ex.take_oldest().unwrap();
            seen.push(f.index);
            ex.recycle(f);
        }
        assert_eq!(seen, (0..10).collect::<Vec<u64>>());
        assert_eq!(ex.stats().dropped, 0);
    }

    #[test]
    fn close_and_stop_flags() {
        let ex = FrameExchange::new(1, 1, 1);
        assert!(!ex.is_closed() && !ex.stop_requested());
        ex.close();
        ex.request_stop();
        assert!(ex.is_closed() && ex.stop_requested());
    }

    /// One step of a random schedule of both sides' calls.
    #[derive(Debug, Clone, Copy)]
    enum Op {
        Acquire,
        TryAcquire,
        Publish,
        TryPublish,
        TakeNewest,
        TakeOldest,
        RecycleHeld,
    }

    fn op() -> impl proptest::strategy::Strategy<Value = Op> {
        use proptest::prelude::*;
        prop_oneof![
            Just(Op::Acquire),
            Just(Op::TryAcquire),
            Just(Op::Publish),
            Just(Op::TryPublish),
            Just(Op::TakeNewest),
            Just(Op::TakeOldest),
            Just(Op::RecycleHeld),
        ]
    }

    proptest::proptest! {
        /// Any schedule of calls against a model of the two queues: no frame is lost or made
        /// (an acquire fails only when every frame is held), frames come out oldest-first or
        /// newest-only as documented, and the counters add up.
        #[test]
        fn any_schedule_keeps_every_frame_and_the_counts(
            capacity in 1usize..5,
            ops in proptest::collection::vec(op(), 0..200),
        ) {
            use std::collections::VecDeque;
            let ex = FrameExchange::new(capacity, 2, 2);
            let frames = ex.frame_count();
            // Frames in the callers' hands: acquired (to publish) and taken (to recycle).
            let mut acquired: Vec<Box<DepthFrame>> = Vec::new();
            let mut taken: Vec<Box<DepthFrame>> = Vec::new();
            let mut filled: VecDeque<u64> = VecDeque::new();
            let (mut next, mut published, mut dropped, mut handed) = (0u64, 0u64, 0u64, 0u64);
            for op in ops {
                let held = acquired.len() + taken.len();
                match op {
                    Op::Acquire => match ex.acquire() {
                        Some(f) => {
                            if held + filled.len() == frames {
                                // No free frame: the oldest published one was taken back.
                                proptest::prop_assert_eq!(filled.pop_front(), Some(f.index));
                                dropped += 1;
                            }
                            acquired.push(f);
                        }
                        None => proptest::prop_assert_eq!(held, frames),
                    },
                    Op::TryAcquire => match ex.try_acquire() {
                        Some(f) => acquired.push(f),
                        None => proptest::prop_assert_eq!(held + filled.len(), frames),
                    },
                    Op::Publish => {
                        if let Some(mut f) = acquired.pop() {
                            f.index = next;
                            next += 1;
                            ex.publish(f);
                            published += 1;
                            filled.push_back(next - 1);
                            if filled.len() > capacity {
                                filled.pop_front();
                                dropped += 1;
                            }
                        }
                    }
                    Op::TryPublish => {
                        if let Some(mut f) = acquired.pop() {
                            f.index = next;
                            match ex.try_publish(f) {
                                Ok(()) => {
                                    proptest::prop_assert!(filled.len() < capacity);
                                    filled.push_back(next);
                                    next += 1;
                                    published += 1;
                                }
                                Err(f) => {
                                    proptest::prop_assert_eq!(filled.len(), capacity);
                                    acquired.push(f);
                                }
                            }
                        }
                    }
                    Op::TakeNewest => match ex.take_newest() {
                        Some(f) => {
                            proptest::prop_assert_eq!(filled.back().copied(), Some(f.index));
                            dropped += filled.len() as u64 - 1;
                            filled.clear();
                            handed += 1;
                            taken.push(f);
                        }
                        None => proptest::prop_assert!(filled.is_empty()),
                    },
                    Op::TakeOldest => match ex.take_oldest() {
                        Some(f) => {
                            proptest::prop_assert_eq!(filled.pop_front(), Some(f.index));
                            handed += 1;
                            taken.push(f);
                        }
                        None => proptest::prop_assert!(filled.is_empty()),
                    },
                    Op::RecycleHeld => {
                        if let Some(f) = taken.pop().or_else(|| acquired.pop()) {
                            ex.recycle(f);
                        }
                    }
                }
                let stats = ex.stats();
                proptest::prop_assert_eq!(
                    (stats.published, stats.taken, stats.dropped),
                    (published, handed, dropped)
                );
            }
            // Everything handed back: every frame is free again.
            for f in acquired.drain(..).chain(taken.drain(..)) {
                ex.recycle(f);
            }
            while let Some(f) = ex.take_oldest() {
                ex.recycle(f);
            }
            let mut all = Vec::new();
            while let Some(f) = ex.try_acquire() {
                all.push(f);
            }
            proptest::prop_assert_eq!(all.len(), frames);
        }
    }
}
