//! The depth encoder in tract, on one thread: one call of the exported chunk (8 crops of
//! 64×64) with the f32 and the int8 (QLinearConv/QLinearMatMul) graphs of the shipped mug model,
//! and 100 crops through `Encoder::encode` (13 calls, the last one padded); and LatentNet on one
//! cloud. Guards the budgets: ≤ 0.25 ms per crop in the best chunk size, ≤ 5 ms per
//! LatentNet call.
//!
//! Times are this thread's CPU time. Run:
//! `cargo bench --bench encoder -- --warm-up-time 1 --measurement-time 3`.

mod common;

use common::cpu_timed;
use criterion::{Criterion, criterion_group};
use icaps::Category;
use icaps::nn::{CategoryModels, Precision};
use icaps::rng::Rng;
use std::hint::black_box;

fn bench_encoder(c: &mut Criterion) {
    let dir = CategoryModels::dir_of(&CategoryModels::shipped_root(), Category::Mug);
    let mut rng = Rng::new(3);
    for precision in [Precision::F32, Precision::Int8] {
        let mut models = match CategoryModels::load(&dir, Category::Mug, precision) {
            Ok(m) => m,
            Err(e) => {
                eprintln!("skipping {precision:?}: {e}");
                continue;
            }
        };
        let enc = &mut models.encoder;
        let (chunk, len, dim) = (enc.chunk(), enc.crop_len(), enc.code_dim());
        let crops: Vec<f32> = (0..100 * len).map(|_| rng.uniform_f32()).collect();
        let mut codes = vec![0.0f32; 100 * dim];
        let name = format!("{precision:?}").to_lowercase();
        c.bench_function(&format!("encoder_{name}/chunk_{chunk}"), |b| {
            b.iter_custom(|iters| {
                cpu_timed(iters, || {
                    enc.encode(black_box(&crops[..chunk * len]), &mut codes[..chunk * dim])
                        .expect("encode");
                })
            })
        });
        c.bench_function(&format!("encoder_{name}/100_crops"), |b| {
            b.iter_custom(|iters| {
                cpu_timed(iters, || {
                    enc.encode(black_box(&crops), &mut codes).expect("encode");
                })
            })
        });
    }
}

/// LatentNet in tract on one thread, one cloud per call (budget: ≤ 5 ms per call).
fn bench_latentnet(c: &mut Criterion) {
    let dir = CategoryModels::dir_of(&CategoryModels::shipped_root(), Category::Mug);
    let mut models = match CategoryModels::load(&dir, Category::Mug, Precision::F32) {
        Ok(m) => m,
        Err(e) => {
            eprintln!("skipping latentnet: {e}");
            return;
        }
    };
    let net = &mut models.latentnet;
    let mut rng = Rng::new(5);
    let points: Vec<f32> = (0..net.points() * 3)
        .map(|_| rng.uniform_f32() - 0.5)
        .collect();
    let mut latent = vec![0.0f32; net.latent_dim()];
    c.bench_function("latentnet_f32/one_cloud", |b| {
        b.iter_custom(|iters| {
            cpu_timed(iters, || {
                net.predict(black_box(&points), &mut latent)
                    .expect("predict");
            })
        })
    });
}

criterion_group!(benches, bench_encoder, bench_latentnet);

fn main() {
    benches();
    Criterion::default().configure_from_args().final_summary();
}
