//! Shape-stage benchmarks: the SDF decoder on a refinement's worth of points, and one whole
//! Levenberg–Marquardt pose refinement, on one core, with the shipped mug decoder (latent 64,
//! 5 × 128 ReLU, skip into layer 2; `training/icaps_train/deepsdf.py`) at its prior-mean
//! latent.
//!
//! - `sdf_500_values`: 500 points, SDF only. Guards the blocked forward kernel (66.4 kMAC a
//!   point with the latent folded).
//! - `sdf_500_values_and_gradients`: the same with the input gradient (the backward pass,
//!   132.9 kMAC a point). Guards the per-iteration cost of the refinement.
//! - `refine_500_points`: `PoseRefiner::refine` from a pose 2 cm / 6° off on 500 points that lie
//!   on the decoder's own zero level set (extracted with `shape::surface`), default config
//!   (at most 8 trial steps, so at most 9 evaluations with gradients). Guards the keyframe
//!   refinement budget.
//!
//! kMAC a point and the implied GMAC/s are printed, then p50 / p99 of single calls.
//!
//! Times are this thread's CPU time (Linux `CLOCK_THREAD_CPUTIME_ID`; wall time elsewhere), so
//! that other processes on a shared machine do not inflate them.
//!
//! Run: `cargo bench --bench refine -- --warm-up-time 1 --measurement-time 3`; reference
//! numbers are in `benches/README.md`.

mod common;

use common::cpu_timed;
use std::hint::black_box;
use std::time::Duration;

use criterion::{Criterion, criterion_group};
use icaps::geometry::{ObjectPose, so3_exp};
use icaps::rng::Rng;
use icaps::shape::points::farthest_point_sampling;
use icaps::shape::surface::extract_surface;
use icaps::shape::{PoseRefiner, RefineConfig, Sdf, SdfEvaluator, SdfMlp};
use nalgebra::{Point3, UnitQuaternion, Vector3};

/// Everything the benches share: the evaluator with a latent set, 500 query points, and a
/// refinement problem on the decoder's own surface.
struct Setup {
    eval: SdfEvaluator,
    queries: Vec<Point3<f32>>,
    camera: Vec<Point3<f32>>,
    truth: ObjectPose,
    start: ObjectPose,
}

fn setup() -> Setup {
    let mut rng = Rng::new(41);
    // The shipped mug decoder at its prior-mean latent (0): a real surface to refine against
    // (a random-weight decoder has no zero level set worth the name, and the refinement bench
    // then times an early return).
    let weights = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("models/mug/sdf_decoder.weights.json");
    let mlp = match SdfMlp::load(&weights) {
        Ok(m) => m,
        Err(e) => panic!("{}: {e}", weights.display()),
    };
    let mut eval = SdfEvaluator::new(&mlp);
    if let Err(e) = eval.set_latent(&vec![0.0; mlp.latent_dim()]) {
        panic!("latent: {e}");
    }
    let queries = (0..500)
        .map(|_| {
            Point3::new(
                rng.range(-0.5, 0.5),
                rng.range(-0.5, 0.5),
                rng.range(-0.5, 0.5),
            )
        })
        .collect();
    let surface = extract_surface(&mut eval, 32);
    assert!(
        surface.vertices.len() >= 500,
        "the decoder's surface has {} vertices, fewer than the 500 points the bench needs",
        surface.vertices.len()
    );
    let mut d2 = vec![0.0; surface.vertices.len()];
    let mut idx = vec![0; 500];
    farthest_point_sampling(&surface.vertices, &mut d2, &mut idx);
    let truth = ObjectPose::new(
        UnitQuaternion::from_euler_angles(2.6, 0.5, -0.3),
        Vector3::new(0.05, -0.02, 0.8),
        0.2,
    );
    let camera = idx
        .iter()
        .map(|&i| truth.transform_point(&surface.vertices[i]))
        .collect();
    let start = ObjectPose::new(
        truth.rotation * so3_exp(&(Vector3::new(0.6, -0.5, 0.62).normalize() * 6f32.to_radians())),
        truth.translation_m + Vector3::new(-0.3, 0.8, 0.5).normalize() * 0.02,
        truth.size_m,
    );
    Setup {
        eval,
        queries,
        camera,
        truth,
        start,
    }
}

fn bench_refine(c: &mut Criterion) {
    let mut s = setup();
    let mut sdf = vec![0.0f32; 500];
    let mut grad = vec![Vector3::zeros(); 500];
    c.bench_function("sdf_500_values", |b| {
        b.iter_custom(|iters| {
            cpu_timed(iters, || {
                s.eval.evaluate(black_box(&s.queries), &mut sdf, None);
                black_box(&sdf);
            })
        })
    });
    c.bench_function("sdf_500_values_and_gradients", |b| {
        b.iter_custom(|iters| {
            cpu_timed(iters, || {
                s.eval
                    .evaluate(black_box(&s.queries), &mut sdf, Some(&mut grad));
                black_box((&sdf, &grad));
            })
        })
    });
    let mut refiner = match PoseRefiner::new(RefineConfig::default(), 500) {
        Ok(r) => r,
        Err(e) => panic!("default config: {e}"),
    };
    c.bench_function("refine_500_points", |b| {
        b.iter_custom(|iters| {
            cpu_timed(iters, || {
                black_box(refiner.refine(&mut s.eval, black_box(&s.camera), &s.start));
            })
        })
    });
}

/// MAC counts, throughput, the refinement's result, and p50 / p99 of single calls.
fn report() {
    let mut s = setup();
    let (fwd, both) = (s.eval.macs_per_point(false), s.eval.macs_per_point(true));
    let mut sdf = vec![0.0f32; 500];
    let mut grad = vec![Vector3::zeros(); 500];
    let tail = |name: &str, mut times: Vec<Duration>, macs: Option<usize>| {
        times.sort();
        let at = |q: f64| times[((times.len() - 1) as f64 * q).round() as usize];
        let rate = macs.map_or(String::new(), |m| {
            format!(
                ", {:.2} GMAC/s at p50",
                m as f64 / at(0.5).as_secs_f64() / 1e9
            )
        });
        println!(
            "{name}: p50 {:?}, p99 {:?} over {} calls{rate}",
            at(0.5),
            at(0.99),
            times.len()
        );
    };
    println!(
        "decoder: {:.1} kMAC a point for values, {:.1} kMAC with gradients",
        fwd as f64 / 1e3,
        both as f64 / 1e3
    );
    let values = (0..300)
        .map(|_| cpu_timed(1, || s.eval.evaluate(&s.queries, &mut sdf, None)))
        .collect();
    tail("sdf_500_values", values, Some(500 * fwd));
    let grads = (0..300)
        .map(|_| cpu_timed(1, || s.eval.evaluate(&s.queries, &mut sdf, Some(&mut grad))))
        .collect();
    tail("sdf_500_values_and_gradients", grads, Some(500 * both));
    if let Some(peak) = fma_peak_gflops() {
        let values: Vec<Duration> = (0..300)
            .map(|_| cpu_timed(1, || s.eval.evaluate(&s.queries, &mut sdf, None)))
            .collect();
        let mut sorted = values;
        sorted.sort();
        let achieved = 2.0 * (500 * fwd) as f64 / sorted[sorted.len() / 2].as_secs_f64() / 1e9;
        println!(
            "one core's AVX2 FMA peak (measured): {peak:.1} GFLOP/s; sdf_500_values at p50: \
             {achieved:.1} GFLOP/s, {:.0} % of it",
            100.0 * achieved / peak
        );
    }
    let Ok(mut refiner) = PoseRefiner::new(RefineConfig::default(), 500) else {
        return;
    };
    let out = refiner.refine(&mut s.eval, &s.camera, &s.start);
    println!(
        "refine: {} trial steps, converged {}, cost {:.4} -> {:.4}, inliers {:.3}, error {:.2} mm / {:.3} deg",
        out.iterations,
        out.converged,
        out.initial_cost,
        out.final_cost,
        out.inlier_fraction,
        (out.pose.translation_m - s.truth.translation_m).norm() * 1e3,
        out.pose.rotation.angle_to(&s.truth.rotation).to_degrees()
    );
    let refines = (0..100)
        .map(|_| {
            cpu_timed(1, || {
                black_box(refiner.refine(&mut s.eval, &s.camera, &s.start));
            })
        })
        .collect();
    tail("refine_500_points", refines, None);
}

/// One core's fused multiply-add throughput, GFLOP/s (2 per lane per FMA): twelve independent
/// 8-wide chains with no memory traffic, enough to keep two FMA pipes of latency 4-5 busy.
/// `None` without AVX2 and FMA.
fn fma_peak_gflops() -> Option<f64> {
    #[cfg(target_arch = "x86_64")]
    if std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma") {
        const ROUNDS: u64 = 20_000_000;
        let mut best = Duration::MAX;
        for _ in 0..5 {
            // SAFETY: the CPU supports AVX2 and FMA, checked above.
            best = best.min(cpu_timed(1, || {
                black_box(unsafe { fma_chains(ROUNDS) });
            }));
        }
        return Some((ROUNDS * 12 * 8 * 2) as f64 / best.as_secs_f64() / 1e9);
    }
    None
}

/// # Safety
/// The CPU must support AVX2 and FMA.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn fma_chains(rounds: u64) -> f32 {
    use std::arch::x86_64::{
        __m256, _mm256_add_ps, _mm256_fmadd_ps, _mm256_set1_ps, _mm256_storeu_ps,
    };
    let a = _mm256_set1_ps(black_box(0.999_9));
    let b = _mm256_set1_ps(black_box(1e-7));
    let mut acc: [__m256; 12] = std::array::from_fn(|i| _mm256_set1_ps(i as f32));
    for _ in 0..rounds {
        for x in &mut acc {
            *x = _mm256_fmadd_ps(*x, a, b);
        }
    }
    let sum = acc
        .iter()
        .fold(_mm256_set1_ps(0.0), |s, x| _mm256_add_ps(s, *x));
    let mut out = [0.0f32; 8];
    // SAFETY: `out` holds 8 floats.
    unsafe { _mm256_storeu_ps(out.as_mut_ptr(), sum) };
    out.iter().sum()
}

criterion_group!(benches, bench_refine);

fn main() {
    benches();
    Criterion::default().configure_from_args().final_summary();
    report();
}
