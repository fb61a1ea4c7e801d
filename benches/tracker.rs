//! One tracking step of the real tracker (shipped mug models, level-2 codebook) on frames of a
//! generated sequence, swept over the particle count: crop + normalise, encoder, similarity and
//! the filter together (the per-frame budget). One encoder thread, this thread's CPU
//! time, so the numbers do not depend on what else runs; after criterion, the same steps with
//! two encoder threads are timed on the wall clock and their per-stage p50 / p99 printed.
//!
//! Run: `cargo bench --bench tracker -- --warm-up-time 1 --measurement-time 5`.

mod common;

use common::cpu_timed;
use criterion::{BenchmarkId, Criterion, criterion_group};
use icaps::Category;
use icaps::app::track::TrackOptions;
use icaps::dataset::annotation::FrameData;
use icaps::filter::crop::DepthView;
use icaps::tracker::kit::CategoryKit;
use icaps::tracker::{StageTimings, TrackerParams};
use icaps::world::scene::SceneGenerator;
use icaps::world::suite::SuiteSpec;
use std::hint::black_box;

/// Frames of the smoke suite's mug scene.
fn frames(n: usize) -> Vec<FrameData> {
    let spec = SuiteSpec::named("smoke").expect("smoke suite");
    let scene = spec
        .scene_specs()
        .into_iter()
        .find(|s| s.targets[0].category == Category::Mug)
        .expect("a mug scene");
    let mut generator = SceneGenerator::new(scene).expect("scene");
    let mut out = Vec::new();
    for _ in 0..n {
        let mut f = FrameData::empty();
        if !generator.next_frame(&mut f).expect("frame") {
            break;
        }
        out.push(f);
    }
    out
}

fn view(f: &FrameData) -> DepthView<'_> {
    DepthView {
        width: f.width,
        height: f.height,
        depth_mm: &f.depth_mm,
    }
}

fn bench_step(c: &mut Criterion) {
    let frames = frames(12);
    let mut opts = TrackOptions::new();
    opts.cache = std::env::temp_dir().join("icaps-bench-cache");
    opts.show_progress = false;
    let kit = CategoryKit::load(Category::Mug, &opts.kit(), |_, _| {}).expect("models");
    let k = icaps::geometry::Intrinsics::NOCS_REAL;
    let mut group = c.benchmark_group("track_step");
    for n in [25usize, 50, 100, 200] {
        let mut params = TrackerParams::shipped(Category::Mug).unwrap();
        params.filter.particles = n;
        let mut tracker = kit.tracker(k, params, 1).expect("tracker");
        tracker
            .step(
                view(&frames[0]),
                &frames[0].detection_mask,
                &frames[0].annotation.detections,
            )
            .expect("init");
        let mut i = 1;
        group.bench_with_input(BenchmarkId::new("one_thread", n), &n, |b, _| {
            b.iter_custom(|iters| {
                cpu_timed(iters, || {
                    let f = &frames[1 + i % (frames.len() - 1)];
                    i += 1;
                    black_box(
                        tracker
                            .step(view(f), &f.detection_mask, &f.annotation.detections)
                            .expect("step"),
                    );
                })
            })
        });
    }
    group.finish();
    // Wall clock, two encoder threads, per stage.
    for n in [50usize, 100] {
        let mut params = TrackerParams::shipped(Category::Mug).unwrap();
        params.filter.particles = n;
        let mut tracker = kit.tracker(k, params, 2).expect("tracker");
        tracker
            .step(
                view(&frames[0]),
                &frames[0].detection_mask,
                &frames[0].annotation.detections,
            )
            .expect("init");
        let mut times: Vec<StageTimings> = Vec::new();
        for r in 0..200 {
            let f = &frames[1 + r % (frames.len() - 1)];
            times.push(
                tracker
                    .step(view(f), &f.detection_mask, &f.annotation.detections)
                    .expect("step")
                    .times,
            );
        }
        let q = |g: fn(&StageTimings) -> f32, p: f32| {
            let mut v: Vec<f32> = times.iter().map(g).collect();
            v.sort_by(f32::total_cmp);
            v[((v.len() - 1) as f32 * p) as usize]
        };
        println!(
            "wall, 2 encoder threads, {n} particles: total p50 {:.1} ms p99 {:.1} ms | crop {:.1} \
             encode {:.1} similarity {:.1} filter {:.1} (p50, ms)",
            q(|t| t.total_ms, 0.5),
            q(|t| t.total_ms, 0.99),
            q(|t| t.crop_ms, 0.5),
            q(|t| t.encode_ms, 0.5),
            q(|t| t.similarity_ms, 0.5),
            q(|t| t.filter_ms, 0.5)
        );
    }
}

criterion_group!(benches, bench_step);

fn main() {
    benches();
    Criterion::default().configure_from_args().final_summary();
}
