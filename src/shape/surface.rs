//! The decoded surface: a triangle mesh of the zero level set of an [`Sdf`] over the canonical
//! box, by marching tetrahedra, and the 3D box extents it implies.
//!
//! # Method
//! The box `[−0.6, 0.6]³` (the unit-diagonal object plus margin) is cut into `resolution³` cubes
//! and each cube into six tetrahedra around its main diagonal (corner 0 to corner 7: the paths
//! 0 → e_a → e_a + e_b → 7 over the six orders of the axes). Every cube is cut the same way, so
//! the tetrahedra of neighbouring cubes share their faces and the surface has no cracks. Inside a
//! tetrahedron the SDF is taken as linear between the corners, so its zero set there is a plane
//! section: where one corner's sign differs from the other three, a triangle across the three
//! edges that leave that corner; where two differ from two, a quadrilateral across the four
//! edges that join the pairs (two triangles). Each crossing point is linearly interpolated on its
//! grid edge and shared by every triangle that uses the edge, so the mesh is closed wherever the
//! surface stays inside the box. Triangles are turned to face from the negative (inside) corners
//! to the positive ones: counter-clockwise seen from outside, as `mesh` expects.

use crate::mesh::Mesh;
use crate::shape::sdf::Sdf;
use nalgebra::{Point3, Vector3};
use std::collections::HashMap;

/// Half side of the extraction box in canonical units: the object's tight box lies in
/// `[−0.5, 0.5]³` (diagonal 1), and the decoder's band reaches 0.1 beyond its surface.
pub const CANONICAL_HALF_EXTENT: f32 = 0.6;

/// The six tetrahedra of a cube, as corner numbers (bit 0 = +x, bit 1 = +y, bit 2 = +z).
const TETRAHEDRA: [[usize; 4]; 6] = {
    let orders = [
        [0, 1, 2],
        [0, 2, 1],
        [1, 0, 2],
        [1, 2, 0],
        [2, 0, 1],
        [2, 1, 0],
    ];
    let mut out = [[0usize; 4]; 6];
    let mut t = 0;
    while t < 6 {
        let [a, b, _] = orders[t];
        out[t] = [0, 1 << a, (1 << a) | (1 << b), 7];
        t += 1;
    }
    out
};

/// The zero level set of `sdf` on a grid of `resolution` cubes per axis over
/// `[−CANONICAL_HALF_EXTENT, CANONICAL_HALF_EXTENT]³` (canonical frame; grid step
/// `1.2 / resolution`). Non-finite SDF values count as outside. An empty mesh for
/// `resolution == 0` or when the SDF does not change sign in the box.
///
/// Allocates (the grid of `(resolution + 1)³` values and the mesh): for reconstructions and
/// pictures, not the per-frame loop.
pub fn extract_surface(sdf: &mut impl Sdf, resolution: usize) -> Mesh {
    if resolution == 0 {
        return Mesh::new(Vec::new(), Vec::new());
    }
    let n = resolution + 1;
    let step = 2.0 * CANONICAL_HALF_EXTENT / resolution as f32;
    let at = |i: usize| -CANONICAL_HALF_EXTENT + step * i as f32;
    let grid_point = |g: usize| Point3::new(at(g % n), at((g / n) % n), at(g / (n * n)));
    let points: Vec<Point3<f32>> = (0..n * n * n).map(grid_point).collect();
    let mut values = vec![0.0f32; points.len()];
    sdf.evaluate(&points, &mut values, None);
    for v in values.iter_mut().filter(|v| !v.is_finite()) {
        *v = 1.0;
    }

    let mut vertices = Vec::new();
    let mut triangles = Vec::new();
    let mut on_edge: HashMap<(usize, usize), u32> = HashMap::new();
    let mut crossing = |a: usize, b: usize, vertices: &mut Vec<Point3<f32>>| -> u32 {
        let key = (a.min(b), a.max(b));
        *on_edge.entry(key).or_insert_with(|| {
            let (fa, fb) = (values[key.0], values[key.1]);
            let t = fa / (fa - fb);
            let (pa, pb) = (points[key.0], points[key.1]);
            vertices.push(pa + (pb - pa) * t);
            (vertices.len() - 1) as u32
        })
    };
    for k in 0..resolution {
        for j in 0..resolution {
            for i in 0..resolution {
                let corner: [usize; 8] = std::array::from_fn(|c| {
                    (i + (c & 1)) + n * ((j + ((c >> 1) & 1)) + n * (k + ((c >> 2) & 1)))
                });
                let negative = corner.iter().filter(|&&g| values[g] < 0.0).count();
                if negative == 0 || negative == 8 {
                    continue;
                }
                for tet in TETRAHEDRA {
                    let g = tet.map(|c| corner[c]);
                    let (inside, outside) = split_by_sign(&g, &values);
                    let faces: &[[(usize, usize); 3]] = match (inside.len(), outside.len()) {
                        (1, 3) => &[[
                            (inside[0], outside[0]),
                            (inside[0], outside[1]),
                            (inside[0], outside[2]),
                        ]],
                        (3, 1) => &[[
                            (outside[0], inside[0]),
                            (outside[0], inside[1]),
                            (outside[0], inside[2]),
                        ]],
                        // Inside a, b; outside c, d: the crossings on ac, ad, bd, bc form a cycle.
                        (2, 2) => &[
                            [
                                (inside[0], outside[0]),
                                (inside[0], outside[1]),
                                (inside[1], outside[1]),
                            ],
                            [
                                (inside[0], outside[0]),
                                (inside[1], outside[1]),
                                (inside[1], outside[0]),
                            ],
                        ],
                        _ => &[],
                    };
                    let centre = |set: &[usize]| {
                        set.iter().map(|&g| points[g].coords).sum::<Vector3<f32>>()
                            / set.len() as f32
                    };
                    let outward = centre(&outside) - centre(&inside);
                    for face in faces {
                        let mut tri = face.map(|(a, b)| crossing(a, b, &mut vertices));
                        // Orientation from the edge midpoints: the same winding as the
                        // crossings, and never degenerate (a crossing at a zero-valued corner
                        // can make the interpolated triangle flat).
                        let [m0, m1, m2] = face.map(|(a, b)| {
                            Point3::from((points[a].coords + points[b].coords) * 0.5)
                        });
                        if (m1 - m0).cross(&(m2 - m0)).dot(&outward) < 0.0 {
                            tri.swap(1, 2);
                        }
                        triangles.push(tri);
                    }
                }
            }
        }
    }
    Mesh::new(vertices, triangles)
}

/// The grid indices of a tetrahedron's corners with a negative value, and the others.
fn split_by_sign(
    g: &[usize; 4],
    values: &[f32],
) -> (heapless::Vec<usize, 4>, heapless::Vec<usize, 4>) {
    let mut inside = heapless::Vec::new();
    let mut outside = heapless::Vec::new();
    for &c in g {
        // Capacity 4 holds all four corners, so neither push can fail.
        let _ = if values[c] < 0.0 {
            inside.push(c)
        } else {
            outside.push(c)
        };
    }
    (inside, outside)
}

/// Side lengths of the axis-aligned box around `mesh`'s vertices (zero for an empty mesh): for a
/// decoded shape in the canonical frame, its 3D box extents in canonical units (× the size for
/// metres).
pub fn extents(mesh: &Mesh) -> Vector3<f32> {
    mesh.bounds()
        .map_or_else(Vector3::zeros, |(lo, hi)| hi - lo)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::shape::sdf::{BoxSdf, SphereSdf};
    use crate::world::shapes::{check_closed_oriented, signed_volume};

    #[test]
    fn sphere_surface_is_closed_on_the_sphere_with_its_volume() {
        let (centre, r) = (Point3::new(0.05, -0.02, 0.0), 0.3f32);
        let mut s = SphereSdf { centre, radius: r };
        let resolution = 40;
        let step = 1.2 / resolution as f32;
        let mesh = extract_surface(&mut s, resolution);
        assert!(
            mesh.triangles.len() > 1000,
            "{} triangles",
            mesh.triangles.len()
        );
        check_closed_oriented(&mesh).unwrap();
        // Linear interpolation along a grid edge of the exact SDF: off by ≲ step²/(2r) = 0.0015.
        for v in &mesh.vertices {
            let e = ((v - centre).norm() - r).abs();
            assert!(e < 0.0015, "vertex {v:?} is {e} off the sphere");
        }
        // Chords cut inside the sphere: the volume is a little low, by well under 2 %.
        let volume = signed_volume(&mesh);
        let want = 4.0 / 3.0 * std::f64::consts::PI * (r as f64).powi(3);
        assert!(volume < want && volume > 0.98 * want, "{volume} vs {want}");
        let e = extents(&mesh);
        for k in 0..3 {
            assert!((e[k] - 2.0 * r).abs() < step, "extent {k}: {}", e[k]);
        }
    }

    #[test]
    fn box_extents_within_a_grid_step_and_written_as_ply() {
        // Faces on grid planes, to exercise zero-valued corners.
        let half = Vector3::new(0.3, 0.2, 0.1);
        let mut b = BoxSdf { half_extents: half };
        let resolution = 48;
        let step = 1.2 / resolution as f32;
        let mesh = extract_surface(&mut b, resolution);
        check_closed_oriented(&mesh).unwrap();
        let e = extents(&mesh);
        for k in 0..3 {
            assert!(
                (e[k] - 2.0 * half[k]).abs() < step,
                "extent {k}: {} vs {}",
                e[k],
                2.0 * half[k]
            );
        }
        let mut f = vec![0.0; mesh.vertices.len()];
        b.evaluate(&mesh.vertices, &mut f, None);
        // Off the faces the SDF is linear and the crossings exact; near edges and corners the
        // cut rounds them by less than half a step.
        let worst = f.iter().fold(0.0f32, |m, v| m.max(v.abs()));
        assert!(worst < 0.5 * step, "a vertex is {worst} off the box");
        let path = std::env::temp_dir().join(format!("icaps_surface_{}.ply", std::process::id()));
        mesh.write_ply(&path).unwrap();
        let back = Mesh::read(&path).unwrap();
        std::fs::remove_file(&path).unwrap();
        assert_eq!(back.triangles, mesh.triangles);
        assert_eq!(back.vertices.len(), mesh.vertices.len());
    }

    #[test]
    fn no_sign_change_and_zero_resolution_give_empty_meshes() {
        let mut far = SphereSdf {
            centre: Point3::new(5.0, 0.0, 0.0),
            radius: 0.1,
        };
        assert!(extract_surface(&mut far, 8).triangles.is_empty());
        assert!(extract_surface(&mut far, 0).vertices.is_empty());
        assert_eq!(
            extents(&Mesh::new(Vec::new(), Vec::new())),
            Vector3::zeros()
        );
    }
}
