//! Renderer benchmarks: the depth rasteriser on a full frame and on crops, and the mesh signed
//! distance query, all on one core with a ~10k-triangle torus built here.
//!
//! - `frame_640x480_10k_tris`: clear a 640×480 buffer and draw a 10,000-triangle torus that
//!   covers about half the image (NOCS-REAL intrinsics). Guards the per-frame cost of the
//!   synthetic world (scenes, test sequences): target ≤ 5 ms.
//! - `crops_100_64x64`: 100 crops of 64×64, each the whole object at a different rotation with
//!   its own crop intrinsics: clear + draw per crop, with back-face culling on, as the codebook
//!   (`codebook::build`) and training-target (`datagen::ae`) renders of a closed canonical mesh
//!   draw them. Guards the per-call overhead (transform, triangle setup, no allocation, no
//!   full-frame work) those renders pay per crop: target ≤ 10 ms for the 100.
//! - `crops_100_64x64_no_culling`: the same without culling (open meshes, scene renders).
//! - `crops_100_64x64_2k5_tris`: the same culled crops of a 2,500-triangle torus (the cost
//!   scales with the triangle count).
//! - `crops_100_64x64_lod`: the same culled crops of the 10k torus drawn through its levels of
//!   detail (`LodMesh`, built once outside the timing; the per-crop level choice is timed), as
//!   the codebook and training-target renders draw them. Guards the crop target through the
//!   path those renders take.
//! - `sdf_query_10k_tris_x1000`: 1,000 signed-distance queries against the same torus, points
//!   spread over its box and around it. Guards the BVH and closest-feature code: target a few
//!   µs per query.
//!
//! After criterion, single frames and crops are timed one by one and their p50 / p99 printed.
//!
//! Times are this thread's CPU time (Linux `CLOCK_THREAD_CPUTIME_ID`; wall time elsewhere), so
//! that other processes on a shared machine do not inflate them; criterion's statistics are
//! unchanged.
//!
//! Run: `cargo bench --bench render -- --warm-up-time 1 --measurement-time 3`; reference
//! numbers are in `benches/README.md`.

mod common;

use common::{cpu_timed, thread_cpu_time};
use std::hint::black_box;
use std::time::Duration;

use criterion::{Criterion, criterion_group};
use icaps::geometry::{Intrinsics, ObjectPose};
use icaps::mesh::render::{DepthBuffer, Rasterizer};
use icaps::mesh::{LOD_MAX_ERROR_PX, LodMesh, Mesh, MeshSdf};
use icaps::rng::Rng;
use nalgebra::{Point3, Quaternion, UnitQuaternion, Vector3};

/// A closed torus around y (major radius `big_r`, tube `r`), `2·n_major·n_minor` triangles.
fn torus(big_r: f32, r: f32, n_major: u32, n_minor: u32) -> Mesh {
    let mut vertices = Vec::new();
    for i in 0..n_major {
        let phi = std::f32::consts::TAU * i as f32 / n_major as f32;
        for j in 0..n_minor {
            let theta = std::f32::consts::TAU * j as f32 / n_minor as f32;
            let rho = big_r + r * theta.cos();
            vertices.push(Point3::new(
                rho * phi.cos(),
                r * theta.sin(),
                rho * phi.sin(),
            ));
        }
    }
    let id = |i: u32, j: u32| (i % n_major) * n_minor + j % n_minor;
    let mut triangles = Vec::new();
    for i in 0..n_major {
        for j in 0..n_minor {
            let (a, b, c, d) = (id(i, j), id(i + 1, j), id(i, j + 1), id(i + 1, j + 1));
            triangles.push([a, c, d]);
            triangles.push([a, d, b]);
        }
    }
    Mesh::new(vertices, triangles)
}

fn random_rotation(rng: &mut Rng) -> UnitQuaternion<f32> {
    let [w, x, y, z] = rng.unit_quaternion();
    UnitQuaternion::new_normalize(Quaternion::new(w as f32, x as f32, y as f32, z as f32))
}

fn bench_render(c: &mut Criterion) {
    // 100 × 50 quads: 10,000 triangles, 5,000 vertices; outer radius 0.47 (canonical-ish).
    let mesh = torus(0.35, 0.12, 100, 50);
    let k = Intrinsics::NOCS_REAL;

    // About 370 px across at 0.6 m: half the frame's width.
    let pose = ObjectPose::new(
        UnitQuaternion::from_euler_angles(0.9, 0.3, 0.2),
        Vector3::new(0.0, 0.0, 0.6),
        0.4,
    );
    let mut rasterizer = Rasterizer::new();
    let mut frame = DepthBuffer::new(k.width, k.height);
    c.bench_function("frame_640x480_10k_tris", |b| {
        b.iter_custom(|iters| {
            cpu_timed(iters, || {
                frame.clear();
                rasterizer.draw(&mut frame, &k, black_box(&mesh), black_box(&pose), 1);
                black_box(&frame);
            })
        })
    });

    // Crops: the object at 100 rotations and slightly different places, each crop the square
    // window around its projected bounding sphere, resampled to 64×64.
    let mut rng = Rng::new(17);
    let crops: Vec<(ObjectPose, Intrinsics)> = (0..100)
        .map(|_| {
            let t = Vector3::new(
                rng.range(-0.2, 0.2),
                rng.range(-0.1, 0.1),
                rng.range(0.6, 1.2),
            );
            let pose = ObjectPose::new(random_rotation(&mut rng), t, 0.25);
            let centre = k.project(&Point3::from(t)).unwrap_or(Point3::origin().xy());
            let radius_px = 0.47 * pose.size_m * k.fx / t.z;
            let step = 2.0 * radius_px / 64.0;
            let crop = k.crop(centre.x - radius_px, centre.y - radius_px, step, 64, 64);
            (pose, crop)
        })
        .collect();
    let mut crop_buf = DepthBuffer::new(64, 64);
    // Back-face culling, which the closed torus seen from outside allows, as the codebook and
    // training renders use it.
    let mut culling = Rasterizer::new();
    culling.set_back_face_culling(true);
    c.bench_function("crops_100_64x64", |b| {
        b.iter_custom(|iters| {
            cpu_timed(iters, || {
                for (pose, kc) in &crops {
                    crop_buf.clear();
                    culling.draw(&mut crop_buf, kc, black_box(&mesh), pose, 1);
                    black_box(&crop_buf);
                }
            })
        })
    });

    c.bench_function("crops_100_64x64_no_culling", |b| {
        b.iter_custom(|iters| {
            cpu_timed(iters, || {
                for (pose, kc) in &crops {
                    crop_buf.clear();
                    rasterizer.draw(&mut crop_buf, kc, black_box(&mesh), pose, 1);
                    black_box(&crop_buf);
                }
            })
        })
    });

    // Cost scales with the triangle count: the same culled crops of a 2,500-triangle torus.
    let coarse = torus(0.35, 0.12, 50, 25);
    c.bench_function("crops_100_64x64_2k5_tris", |b| {
        b.iter_custom(|iters| {
            cpu_timed(iters, || {
                for (pose, kc) in &crops {
                    crop_buf.clear();
                    culling.draw(&mut crop_buf, kc, black_box(&coarse), pose, 1);
                    black_box(&crop_buf);
                }
            })
        })
    });

    // The same crops through the levels of detail: built once per mesh, chosen per crop.
    let lod = LodMesh::new(&mesh);
    for (pose, kc) in crops.iter().take(1) {
        let level = lod.level_for(kc, pose);
        let chosen = &lod.levels()[level];
        println!(
            "crops_100_64x64_lod: level {level} of {}, {} triangles, error {} units (budget {LOD_MAX_ERROR_PX} px)",
            lod.levels().len(),
            chosen.mesh.triangles.len(),
            chosen.max_error,
        );
    }
    let mut chosen_levels = vec![0usize; lod.levels().len()];
    for (pose, kc) in &crops {
        chosen_levels[lod.level_for(kc, pose)] += 1;
    }
    println!("crops_100_64x64_lod: crops per level {chosen_levels:?}");
    c.bench_function("crops_100_64x64_lod", |b| {
        b.iter_custom(|iters| {
            cpu_timed(iters, || {
                for (pose, kc) in &crops {
                    crop_buf.clear();
                    let level = black_box(&lod).select(kc, pose);
                    culling.draw(&mut crop_buf, kc, level, pose, 1);
                    black_box(&crop_buf);
                }
            })
        })
    });

    let sdf = match MeshSdf::new(&mesh) {
        Ok(sdf) => sdf,
        Err(e) => panic!("the bench torus must be closed: {e}"),
    };
    let points: Vec<Point3<f32>> = (0..1000)
        .map(|_| {
            Point3::new(
                rng.range(-0.6, 0.6),
                rng.range(-0.3, 0.3),
                rng.range(-0.6, 0.6),
            )
        })
        .collect();
    c.bench_function("sdf_query_10k_tris_x1000", |b| {
        b.iter_custom(|iters| {
            cpu_timed(iters, || {
                let mut sum = 0.0f32;
                for p in &points {
                    sum += sdf.distance(black_box(p));
                }
                black_box(sum);
            })
        })
    });
}

/// p50 and p99 of single calls, in thread CPU time: criterion reports the typical cost, real
/// time fails at the tail.
fn report_tails() {
    let Some(_) = thread_cpu_time() else {
        return;
    };
    let mesh = torus(0.35, 0.12, 100, 50);
    let k = Intrinsics::NOCS_REAL;
    let mut rng = Rng::new(23);
    let mut rasterizer = Rasterizer::new();
    let mut culling = Rasterizer::new();
    culling.set_back_face_culling(true);
    let mut frame = DepthBuffer::new(k.width, k.height);
    let mut crop_buf = DepthBuffer::new(64, 64);
    let tail = |name: &str, mut times: Vec<Duration>| {
        times.sort();
        let at = |q: f64| times[((times.len() - 1) as f64 * q).round() as usize];
        println!(
            "{name}: p50 {:?}, p99 {:?} over {} calls (thread CPU time)",
            at(0.5),
            at(0.99),
            times.len()
        );
    };
    let frames = (0..300)
        .map(|_| {
            let pose = ObjectPose::new(random_rotation(&mut rng), Vector3::new(0.0, 0.0, 0.6), 0.4);
            cpu_timed(1, || {
                frame.clear();
                rasterizer.draw(&mut frame, &k, &mesh, &pose, 1);
            })
        })
        .collect();
    tail("frame_640x480_10k_tris", frames);
    let crops = (0..1000)
        .map(|_| {
            let t = Vector3::new(
                rng.range(-0.2, 0.2),
                rng.range(-0.1, 0.1),
                rng.range(0.6, 1.2),
            );
            let pose = ObjectPose::new(random_rotation(&mut rng), t, 0.25);
            let centre = k.project(&Point3::from(t)).unwrap_or(Point3::origin().xy());
            let radius_px = 0.47 * pose.size_m * k.fx / t.z;
            let kc = k.crop(
                centre.x - radius_px,
                centre.y - radius_px,
                radius_px / 32.0,
                64,
                64,
            );
            cpu_timed(1, || {
                crop_buf.clear();
                culling.draw(&mut crop_buf, &kc, &mesh, &pose, 1);
            })
        })
        .collect();
    tail("one 64x64 crop, 10k tris, culled", crops);
}

criterion_group!(benches, bench_render);

fn main() {
    benches();
    Criterion::default().configure_from_args().final_summary();
    report_tails();
}
