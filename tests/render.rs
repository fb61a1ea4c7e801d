//! The renderer's hot path allocates nothing: after one warm-up draw has grown the scratch,
//! full frames, crops and signed-distance queries run under a counting global allocator with
//! zero allocations, and the buffers keep their addresses.

mod common;

use common::count_allocations;
use icaps::geometry::{Intrinsics, ObjectPose};
use icaps::mesh::render::{DepthBuffer, Rasterizer};
use icaps::mesh::{Mesh, MeshSdf};
use nalgebra::{Point3, UnitQuaternion, Vector3};

/// A closed UV sphere of radius `r` (`2·(rings − 1)·segments` triangles).
fn uv_sphere(r: f32, rings: u32, segments: u32) -> Mesh {
    let mut vertices = vec![Point3::new(0.0, r, 0.0)];
    for i in 1..rings {
        let theta = std::f32::consts::PI * i as f32 / rings as f32;
        for j in 0..segments {
            let phi = std::f32::consts::TAU * j as f32 / segments as f32;
            vertices.push(Point3::new(
                r * theta.sin() * phi.cos(),
                r * theta.cos(),
                r * theta.sin() * phi.sin(),
            ));
        }
    }
    vertices.push(Point3::new(0.0, -r, 0.0));
    let bottom = vertices.len() as u32 - 1;
    let ring = |i: u32, j: u32| 1 + (i - 1) * segments + j % segments;
    let mut triangles = Vec::new();
    for j in 0..segments {
        triangles.push([0, ring(1, j + 1), ring(1, j)]);
        triangles.push([bottom, ring(rings - 1, j), ring(rings - 1, j + 1)]);
    }
    for i in 1..rings - 1 {
        for j in 0..segments {
            let (a, b, c, d) = (
                ring(i, j),
                ring(i, j + 1),
                ring(i + 1, j),
                ring(i + 1, j + 1),
            );
            triangles.push([a, b, d]);
            triangles.push([a, d, c]);
        }
    }
    Mesh::new(vertices, triangles)
}

#[test]
fn steady_state_draws_and_queries_do_not_allocate() {
    let k = Intrinsics::NOCS_REAL;
    let sphere = uv_sphere(0.5, 40, 80);
    // A table that passes behind the camera, so the clipping path runs too.
    let table = Mesh::new(
        vec![
            Point3::new(-5.0, 0.2, -5.0),
            Point3::new(5.0, 0.2, -5.0),
            Point3::new(5.0, 0.2, 5.0),
            Point3::new(-5.0, 0.2, 5.0),
        ],
        vec![[0, 2, 1], [0, 3, 2]],
    );
    let sdf = MeshSdf::new(&sphere).expect("the sphere is closed");
    let mut rasterizer = Rasterizer::new();
    let mut frame = DepthBuffer::new(k.width, k.height);
    let mut crop = DepthBuffer::new(64, 64);
    let pose_at = |i: usize| {
        ObjectPose::new(
            UnitQuaternion::from_euler_angles(0.1 * i as f32, 0.05 * i as f32, 0.0),
            Vector3::new(0.01 * (i % 7) as f32 - 0.03, 0.0, 0.6),
            0.3,
        )
    };
    let table_pose = ObjectPose::at(Vector3::zeros());
    let crop_k = k.crop(220.0, 140.0, 3.2, 64, 64);
    // Warm-up: the scratch grows to the largest mesh.
    rasterizer.draw(&mut frame, &k, &sphere, &pose_at(0), 1);
    let addresses = (frame.depth_m.as_ptr(), crop.depth_m.as_ptr());

    let mut drawn = 0usize;
    let mut sum = 0.0f32;
    let n = count_allocations(|| {
        for i in 0..100 {
            frame.clear();
            rasterizer.draw(&mut frame, &k, &table, &table_pose, 2);
            rasterizer.draw(&mut frame, &k, &sphere, &pose_at(i), 1);
            crop.clear();
            rasterizer.draw(&mut crop, &crop_k, &sphere, &pose_at(i), 1);
            drawn += crop.instance.iter().filter(|&&id| id == 1).count();
            sum += sdf.distance(&Point3::new(0.01 * i as f32, 0.3, -0.2));
        }
    });
    assert_eq!(n, 0, "allocations in the steady state");
    assert_eq!(addresses, (frame.depth_m.as_ptr(), crop.depth_m.as_ptr()));
    // The work was real: the sphere shows in the crops and the frame holds both objects.
    assert!(drawn > 100 * 500, "{drawn}");
    assert!(sum.is_finite());
    assert!(frame.instance.contains(&1) && frame.instance.contains(&2));
}
