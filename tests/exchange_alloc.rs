//! The frame exchange allocates nothing after construction: a counting global allocator (a
//! per-thread counter, armed only while measuring) sees zero allocations over 10,000
//! hand-offs, on one thread and across a capture and a tracker thread, and the frames' buffer
//! addresses never change. Telemetry recording, on the same hand-offs, allocates nothing
//! either.

mod common;

use common::count_allocations;
use icaps::Category;
use icaps::frame::{DepthFrame, FrameDetection};
use icaps::pipeline::{FrameExchange, Stage, Telemetry};
use std::collections::HashSet;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

const HAND_OFFS: u64 = 10_000;
const W: u32 = 64;
const H: u32 = 48;

/// The addresses of one frame: the box and its two pixel buffers.
fn addresses(f: &DepthFrame) -> [usize; 3] {
    [
        f as *const DepthFrame as usize,
        f.depth_mm().as_ptr() as usize,
        f.detection_mask().as_ptr() as usize,
    ]
}

/// Every frame's addresses, taken by acquiring all frames and giving them back.
fn all_addresses(ex: &FrameExchange) -> HashSet<[usize; 3]> {
    let frames: Vec<Box<DepthFrame>> = (0..ex.frame_count())
        .map(|_| ex.try_acquire().expect("every frame is free at rest"))
        .collect();
    let set = frames.iter().map(|f| addresses(f)).collect();
    for f in frames {
        ex.recycle(f);
    }
    set
}

/// What the capture side writes into a frame: pixels, one detection, index, time, name.
fn fill(frame: &mut DepthFrame, i: u64) {
    frame.depth_mm_mut().fill(i as u16);
    frame.detection_mask_mut()[0] = 1;
    frame.detections.clear();
    let _ = frame.push_detection(FrameDetection {
        category: Category::Mug,
        box_px: [0.0, 0.0, 10.0, 10.0],
        score: 0.9,
        mask_id: 1,
        track_hint: Some(3),
    });
    frame.index = i;
    frame.timestamp_s = i as f64 / 30.0;
    frame.set_name(format_args!("scene_1/{i:04}"));
}

#[test]
fn single_thread_hand_offs_allocate_nothing() {
    let ex = FrameExchange::new(3, W, H);
    let before = all_addresses(&ex);
    assert_eq!(before.len(), ex.frame_count());
    let mut seen = Vec::with_capacity(HAND_OFFS as usize);
    let mut telemetry = Telemetry::new();
    telemetry.set_budget(Stage::Total, Duration::from_micros(500));
    let allocations = count_allocations(|| {
        for i in 0..HAND_OFFS {
            let t = Instant::now();
            // Latest wins, with a tracker that keeps up every other frame.
            let mut f = ex.acquire().expect("a frame");
            fill(&mut f, i);
            ex.publish(f);
            if i % 2 == 1 {
                let f = ex.take_newest().expect("a published frame");
                assert_eq!(f.index, i);
                seen.push(addresses(&f));
                ex.recycle(f);
            }
            telemetry.record(Stage::Capture, Duration::from_nanos(i * 100));
            telemetry.record_since(Stage::Total, t);
            telemetry.set_dropped(ex.stats().dropped);
        }
    });
    assert_eq!(allocations, 0, "allocations over {HAND_OFFS} hand-offs");
    let stats = ex.stats();
    assert_eq!(stats.published, HAND_OFFS);
    assert_eq!(stats.taken, HAND_OFFS / 2);
    assert_eq!(stats.dropped, HAND_OFFS / 2);
    assert!(seen.iter().all(|a| before.contains(a)), "a frame moved");
    assert_eq!(telemetry.count(Stage::Total), HAND_OFFS);
    assert_eq!(
        telemetry.max(Stage::Capture),
        Duration::from_nanos((HAND_OFFS - 1) * 100)
    );
    assert_eq!(all_addresses(&ex), before, "buffer addresses changed");
}

#[test]
fn two_thread_hand_offs_allocate_nothing() {
    let ex = FrameExchange::new(3, W, H);
    let before = all_addresses(&ex);
    let capture_done = AtomicBool::new(false);
    let (capture_allocs, (tracker_allocs, taken, seen_ok)) = std::thread::scope(|s| {
        let capture = s.spawn(|| {
            count_allocations(|| {
                for i in 0..HAND_OFFS {
                    let mut f = ex.acquire().expect("a frame");
                    fill(&mut f, i);
                    ex.publish(f);
                }
            })
        });
        let tracker = s.spawn(|| {
            let mut taken = 0u64;
            let mut seen_ok = true;
            let mut last = None;
            let allocs = count_allocations(|| {
                let start = Instant::now();
                loop {
                    let closed = capture_done.load(Ordering::Acquire);
                    match ex.take_newest() {
                        Some(f) => {
                            seen_ok &= before.contains(&addresses(&f));
                            seen_ok &= last.is_none_or(|l| f.index > l);
                            last = Some(f.index);
                            taken += 1;
                            ex.recycle(f);
                        }
                        None if closed => break,
                        None => std::hint::spin_loop(),
                    }
                    if start.elapsed().as_secs() > 60 {
                        break;
                    }
                }
            });
            (allocs, taken, seen_ok)
        });
        let c = capture.join().expect("capture thread");
        capture_done.store(true, Ordering::Release);
        (c, tracker.join().expect("tracker thread"))
    });
    assert_eq!(capture_allocs, 0, "capture thread allocations");
    assert_eq!(tracker_allocs, 0, "tracker thread allocations");
    assert!(seen_ok, "a frame moved or came out of order");
    let stats = ex.stats();
    assert_eq!(stats.published, HAND_OFFS);
    assert_eq!(stats.taken, taken);
    assert_eq!(stats.taken + stats.dropped, HAND_OFFS, "{stats:?}");
    assert!(taken > 0);
    assert_eq!(all_addresses(&ex), before, "buffer addresses changed");
}
