//! A tracking step allocates nothing outside tract after warm-up: a counting global allocator
//! (per-thread, armed only while measuring) sees zero allocations over 1,000 steps of the
//! particle filter (motion, update, estimate, resampling) with its buffers at fixed addresses,
//! and the whole tracker's step (crop, encoder in tract, similarity, filter) allocates the same
//! number of times every frame: tract's per-call tensors, nothing that grows.

mod common;

use common::count_allocations;
use icaps::Category;
use icaps::app::track::TrackOptions;
use icaps::dataset::annotation::FrameData;
use icaps::filter::crop::DepthView;
use icaps::filter::{DetectionEvidence, Hypothesis, Rbpf};
use icaps::geometry::Intrinsics;
use icaps::geometry::rotation_grid::{GridSpec, RotationGrid};
use icaps::rng::Rng;
use icaps::tracker::TrackerParams;
use icaps::tracker::kit::CategoryKit;
use icaps::world::scene::SceneGenerator;
use icaps::world::suite::SuiteSpec;

#[test]
fn the_particle_filter_never_allocates_after_construction() {
    let grid = RotationGrid::new(GridSpec::level(2));
    let params = TrackerParams::shipped(Category::Mug).unwrap();
    let mut f = Rbpf::new(params.filter, params.size, grid.len(), 300);
    let mut rng = Rng::new(9);
    let truth = Hypothesis {
        u: 320.0,
        v: 240.0,
        z: 0.8,
        s: 0.16,
    };
    for h in f.hypotheses_mut()[..300].iter_mut() {
        *h = truth;
    }
    let k = Intrinsics::NOCS_REAL;
    let fill = |f: &mut Rbpf, rng: &mut Rng| {
        let n = f.len();
        for v in f.similarity_mut(n).iter_mut() {
            *v = 0.5 + 0.4 * rng.uniform_f32();
        }
    };
    fill(&mut f, &mut rng);
    f.initialise(300, 0.1, 4, &mut rng);
    let addresses = f.buffer_addresses();
    let evidence = DetectionEvidence {
        centre_px: (320.0, 240.0),
        box_px: [290.0, 210.0, 350.0, 270.0],
        surface_z_m: 0.75,
    };
    let n = count_allocations(|| {
        for _ in 0..1000 {
            f.predict(&grid, Some(&evidence), &mut rng);
            fill(&mut f, &mut rng);
            f.update();
            f.estimate(&k, &grid, false);
            f.resample(&mut rng);
        }
    });
    assert_eq!(n, 0, "allocations in 1,000 filter steps");
    assert_eq!(f.buffer_addresses(), addresses, "a buffer moved");
}

#[test]
fn a_tracking_step_allocates_the_same_every_frame() {
    let spec = SuiteSpec::named("smoke").expect("smoke");
    let scene = spec
        .scene_specs()
        .into_iter()
        .find(|s| s.targets[0].category == Category::Can)
        .expect("a can scene");
    let mut generator = SceneGenerator::new(scene).expect("scene");
    let mut frames = Vec::new();
    for _ in 0..8 {
        let mut fr = FrameData::empty();
        assert!(generator.next_frame(&mut fr).expect("frame"));
        frames.push(fr);
    }
    let mut opts = TrackOptions::new();
    opts.cache = std::env::temp_dir().join(format!("icaps-alloc-cache-{}", std::process::id()));
    opts.show_progress = false;
    let kit = CategoryKit::load(Category::Can, &opts.kit(), |_, _| {}).expect("models");
    let mut params = TrackerParams::shipped(Category::Can).unwrap();
    params.filter.particles = 50;
    params.shape.refine_every_frames = 0;
    let mut tracker = kit
        .tracker(Intrinsics::NOCS_REAL, params, 1)
        .expect("tracker");
    let mut per_step = Vec::new();
    for step in 0..40 {
        let f = &frames[step % frames.len()];
        let depth = DepthView {
            width: f.width,
            height: f.height,
            depth_mm: &f.depth_mm,
        };
        let mut out = None;
        let n = count_allocations(|| {
            out = Some(
                tracker
                    .step(depth, &f.detection_mask, &f.annotation.detections)
                    .expect("step"),
            )
        });
        let out = out.expect("stepped");
        assert!(out.pose.is_some());
        if step >= 5 {
            per_step.push(n);
        }
    }
    let (lo, hi) = (
        per_step.iter().min().unwrap(),
        per_step.iter().max().unwrap(),
    );
    eprintln!("allocations per step (tract's tensors): {lo}..{hi}");
    assert_eq!(lo, hi, "allocations per step vary: {per_step:?}");
    std::fs::remove_dir_all(&opts.cache).ok();
}
