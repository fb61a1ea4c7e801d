//! Codebook similarity: cosine of a batch of particle embeddings against every code, the
//! `n × d · d × m` product at the heart of every frame (paper eq. 3).
//!
//! - `similarity/{naive,sgemm}/N`: N particles (25, 50, 100, 200) against the level-2 grid
//!   (about 2,750 rotations) with 128-d codes; `naive` is the plain triple loop the test uses as
//!   its oracle, `sgemm` the `matrixmultiply` kernel the tracker runs. Guards the kernel choice:
//!   `sgemm` must stay several times faster.
//!
//! Times are this thread's CPU time. Run:
//! `cargo bench --bench codebook -- --warm-up-time 1 --measurement-time 3`.

mod common;

use common::cpu_timed;
use criterion::{BenchmarkId, Criterion, criterion_group};
use icaps::Category;
use icaps::codebook::{Codebook, CodebookHeader, normalise};
use icaps::geometry::rotation_grid::{GridSpec, RotationGrid};
use icaps::rng::Rng;
use std::hint::black_box;

fn book(dim: usize) -> Codebook {
    let grid = RotationGrid::new(GridSpec::level(2));
    let mut rng = Rng::new(1);
    let codes: Vec<f32> = (0..grid.len() * dim)
        .map(|_| rng.normal(0.0, 1.0))
        .collect();
    let header = CodebookHeader {
        category: Category::Mug,
        encoder_sha256: String::new(),
        grid: grid.spec,
        count: grid.len(),
        code_dim: dim,
        crop_px: 64,
        z0: 3.5,
        side_per_size: 0.896,
    };
    Codebook::from_codes(header, grid, codes).expect("sizes agree")
}

fn bench_similarity(c: &mut Criterion) {
    let dim = 128;
    let book = book(dim);
    let mut rng = Rng::new(2);
    let mut group = c.benchmark_group("similarity");
    for n in [25usize, 50, 100, 200] {
        let mut e: Vec<f32> = (0..n * dim).map(|_| rng.normal(0.0, 1.0)).collect();
        e.chunks_mut(dim).for_each(normalise);
        let mut out = vec![0.0f32; n * book.len()];
        group.bench_with_input(BenchmarkId::new("sgemm", n), &n, |b, &n| {
            b.iter_custom(|iters| {
                cpu_timed(iters, || {
                    book.similarity(black_box(&e), n, black_box(&mut out))
                })
            })
        });
        group.bench_with_input(BenchmarkId::new("naive", n), &n, |b, &n| {
            b.iter_custom(|iters| {
                cpu_timed(iters, || {
                    book.similarity_naive(black_box(&e), n, black_box(&mut out))
                })
            })
        });
    }
    group.finish();
}

criterion_group!(benches, bench_similarity);

fn main() {
    benches();
    Criterion::default().configure_from_args().final_summary();
}
