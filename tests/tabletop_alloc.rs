//! The tabletop detector allocates nothing after construction: a counting global allocator
//! (per-thread, armed only while measuring) sees zero allocations over 200 detections on
//! generated 640×480 frames, which also time the detector (printed with `--nocapture`).

mod common;

use common::count_allocations;
use icaps::Category;
use icaps::dataset::annotation::FrameData;
use icaps::detect::{Outcome, Selection, TabletopDetector, TabletopParams};
use icaps::frame::DepthFrame;
use icaps::world::scene::SceneGenerator;
use icaps::world::suite::SuiteSpec;
use std::time::Instant;

#[test]
fn detection_is_allocation_free_and_timed() {
    let mut suite = SuiteSpec::named("synth275").unwrap();
    suite.frames_per_scene = 10;
    let spec = suite.scene_specs().swap_remove(0);
    let k = spec.intrinsics;
    assert_eq!((k.width, k.height), (640, 480));
    let mut generator = SceneGenerator::new(spec).unwrap();
    let mut frames = Vec::new();
    let mut data = FrameData::empty();
    while generator.next_frame(&mut data).unwrap() {
        let mut f = DepthFrame::new(k.width, k.height);
        f.set_intrinsics(k).unwrap();
        f.copy_depth(&data.depth_mm).unwrap();
        f.index = data.annotation.frame as u64;
        frames.push(f);
    }
    let mut detector = TabletopDetector::new(TabletopParams::default(), 640, 480).unwrap();
    let selection = Selection::Category(Category::Can);
    // Warm-up: nothing is allocated lazily, but measure from the second frame on anyway.
    detector.detect(&mut frames[0], selection).unwrap();
    let mut times_ms = [0.0f64; 200];
    let mut detected = 0;
    let n = count_allocations(|| {
        for (i, t) in times_ms.iter_mut().enumerate() {
            let frame = &mut frames[i % 10];
            let start = Instant::now();
            let outcome = detector.detect(frame, selection).unwrap();
            *t = start.elapsed().as_secs_f64() * 1e3;
            detected +=
                matches!(outcome, Outcome::Detected { proposals, .. } if proposals > 0) as usize;
        }
    });
    assert_eq!(n, 0, "allocations in 200 detections");
    assert_eq!(detected, 200, "every frame has proposals");
    times_ms.sort_by(f64::total_cmp);
    eprintln!(
        "tabletop detector, 640x480: p50 {:.2} ms, p99 {:.2} ms, max {:.2} ms",
        times_ms[100], times_ms[197], times_ms[199]
    );
}
