//! The signed distance to a closed, consistently oriented triangle mesh.
//!
//! The unsigned distance is the distance to the closest point over all triangles, found with a
//! bounding-volume hierarchy (BVH) over the triangles. The sign comes from the angle-weighted
//! pseudo-normal of the closest feature (the face, one of its edges, or one of its vertices):
//! for a closed, oriented 2-manifold, `(p − q) · n_feature` is positive exactly when `p` is
//! outside (Bærentzen & Aanæs, "Signed distance computation using the angle weighted
//! pseudonormal", IEEE TVCG 2005). Edge pseudo-normals are the sum of the two face normals;
//! vertex pseudo-normals weight each incident face normal by the face's angle at the vertex.

use nalgebra::{Point3, Vector3};

use super::{Mesh, MeshError};

/// Leaves hold at most this many triangles.
const LEAF_SIZE: usize = 4;

/// The traversal stack size. The BVH splits at the median, so its depth is at most
/// `log2(triangles) + 1 ≤ 32` (check_closed caps triangles below 2³¹), and the traversal pushes
/// at most one entry per level.
const STACK_SIZE: usize = 64;

/// A BVH node. Inner nodes (`count == 0`) have their two children at `first` and `first + 1`;
/// leaves hold triangles `first .. first + count` of [`MeshSdf::tris`].
#[derive(Debug, Clone, Copy)]
struct Node {
    lo: Vector3<f32>,
    hi: Vector3<f32>,
    first: u32,
    count: u32,
}

impl Node {
    /// Squared distance from `p` to the node's box (0 inside).
    #[inline]
    fn dist2(&self, p: &Vector3<f32>) -> f32 {
        let d = (self.lo - p).sup(&(p - self.hi)).sup(&Vector3::zeros());
        d.norm_squared()
    }
}

/// A triangle with what the query needs: its corners and the pseudo-normals of its seven
/// features (face, edges `ab`, `bc`, `ca`, vertices `a`, `b`, `c`), all unit length.
#[derive(Debug, Clone, Copy)]
struct Tri {
    a: Vector3<f32>,
    b: Vector3<f32>,
    c: Vector3<f32>,
    face_n: Vector3<f32>,
    edge_n: [Vector3<f32>; 3],
    vert_n: [Vector3<f32>; 3],
}

/// The closest feature of a triangle to a point.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Feature {
    Face,
    /// Edge `k`: from corner `k` to corner `(k + 1) % 3`.
    Edge(usize),
    Vertex(usize),
}

impl Tri {
    fn pseudo_normal(&self, f: Feature) -> Vector3<f32> {
        match f {
            Feature::Face => self.face_n,
            Feature::Edge(k) => self.edge_n[k],
            Feature::Vertex(k) => self.vert_n[k],
        }
    }

    /// The closest point of the triangle to `p` and the feature it lies on, by the Voronoi
    /// regions of the corners and edges (barycentric tests on `ab`, `ac`).
    #[inline]
    fn closest(&self, p: &Vector3<f32>) -> (Vector3<f32>, Feature) {
        let (a, b, c) = (&self.a, &self.b, &self.c);
        let ab = b - a;
        let ac = c - a;
        let ap = p - a;
        let d1 = ab.dot(&ap);
        let d2 = ac.dot(&ap);
        if d1 <= 0.0 && d2 <= 0.0 {
            return (*a, Feature::Vertex(0));
        }
        let bp = p - b;
        let d3 = ab.dot(&bp);
        let d4 = ac.dot(&bp);
        if d3 >= 0.0 && d4 <= d3 {
            return (*b, Feature::Vertex(1));
        }
        let cp = p - c;
        let d5 = ab.dot(&cp);
        let d6 = ac.dot(&cp);
        if d6 >= 0.0 && d5 <= d6 {
            return (*c, Feature::Vertex(2));
        }
        // Signed areas of the sub-triangles opposite c, b and a (scaled).
        let vc = d1 * d4 - d3 * d2;
        if vc <= 0.0 && d1 >= 0.0 && d3 <= 0.0 {
            let t = d1 / (d1 - d3);
            return (a + ab * t, Feature::Edge(0));
        }
        let vb = d5 * d2 - d1 * d6;
        if vb <= 0.0 && d2 >= 0.0 && d6 <= 0.0 {
            let t = d2 / (d2 - d6);
            return (a + ac * t, Feature::Edge(2));
        }
        let va = d3 * d6 - d5 * d4;
        if va <= 0.0 && d4 - d3 >= 0.0 && d5 - d6 >= 0.0 {
            let t = (d4 - d3) / ((d4 - d3) + (d5 - d6));
            return (b + (c - b) * t, Feature::Edge(1));
        }
        let inv = 1.0 / (va + vb + vc);
        (a + ab * (vb * inv) + ac * (vc * inv), Feature::Face)
    }
}

/// The signed distance to a closed mesh: negative inside, positive outside, in the mesh's units.
///
/// Built once from a mesh (flat arrays: BVH nodes and triangles in leaf order); queries do not
/// allocate and may run from many threads at once.
#[derive(Debug, Clone)]
pub struct MeshSdf {
    nodes: Vec<Node>,
    tris: Vec<Tri>,
}

impl MeshSdf {
    /// Build the BVH and pseudo-normals of `mesh`.
    ///
    /// # Errors
    /// [`MeshError::NotClosed`] if the mesh fails [`Mesh::check_closed`]: without a closed,
    /// consistently oriented surface the sign is undefined.
    pub fn new(mesh: &Mesh) -> Result<MeshSdf, MeshError> {
        let opposite = mesh.closed_edge_opposites()?;
        let n_tris = mesh.triangles.len();
        let corner = |t: usize, k: usize| mesh.vertices[mesh.triangles[t][k] as usize];

        // Face normals and angle-weighted vertex normals, in f64.
        let mut face_n = Vec::with_capacity(n_tris);
        let mut vert_n = vec![Vector3::<f64>::zeros(); mesh.vertices.len()];
        for (t, tri) in mesh.triangles.iter().enumerate() {
            let p = [0, 1, 2].map(|k| corner(t, k).coords.cast::<f64>());
            let n = (p[1] - p[0]).cross(&(p[2] - p[0])).normalize();
            face_n.push(n);
            for k in 0..3 {
                let e1 = p[(k + 1) % 3] - p[k];
                let e2 = p[(k + 2) % 3] - p[k];
                let angle = e1.cross(&e2).norm().atan2(e1.dot(&e2));
                vert_n[tri[k] as usize] += n * angle;
            }
        }
        let tri_data = |t: usize| {
            let edge = |k: usize| {
                let o = opposite[3 * t + k] as usize / 3;
                (face_n[t] + face_n[o]).normalize().cast::<f32>()
            };
            let vert = |k: usize| {
                vert_n[mesh.triangles[t][k] as usize]
                    .normalize()
                    .cast::<f32>()
            };
            Tri {
                a: corner(t, 0).coords,
                b: corner(t, 1).coords,
                c: corner(t, 2).coords,
                face_n: face_n[t].cast::<f32>(),
                edge_n: [edge(0), edge(1), edge(2)],
                vert_n: [vert(0), vert(1), vert(2)],
            }
        };
        let all: Vec<Tri> = (0..n_tris).map(tri_data).collect();

        let centroids: Vec<Vector3<f32>> = all.iter().map(|t| (t.a + t.b + t.c) / 3.0).collect();
        let mut order: Vec<u32> = (0..n_tris as u32).collect();
        let mut nodes = vec![Node {
            lo: Vector3::zeros(),
            hi: Vector3::zeros(),
            first: 0,
            count: 0,
        }];
        build(&mut nodes, 0, &mut order, 0, &all, &centroids);
        let tris = order.iter().map(|&t| all[t as usize]).collect();
        Ok(MeshSdf { nodes, tris })
    }

    /// The signed distance from `p` (mesh coordinates) to the surface: negative inside.
    ///
    /// Allocation-free; a few microseconds for a 10k-triangle mesh (see `benches/render.rs`).
    pub fn distance(&self, p: &Point3<f32>) -> f32 {
        let p = p.coords;
        let (t, d2) = self.closest_triangle(&p);
        let tri = &self.tris[t];
        let (q, feature) = tri.closest(&p);
        let d = d2.sqrt();
        if (p - q).dot(&tri.pseudo_normal(feature)) < 0.0 {
            -d
        } else {
            d
        }
    }

    /// The index (into `tris`) of the triangle closest to `p` and the squared distance to it.
    fn closest_triangle(&self, p: &Vector3<f32>) -> (usize, f32) {
        let mut best = (0usize, f32::INFINITY);
        let mut stack = [(0u32, 0.0f32); STACK_SIZE];
        let mut sp = 0;
        let mut node = 0usize;
        loop {
            let n = &self.nodes[node];
            if n.count > 0 {
                let first = n.first as usize;
                for (i, tri) in self.tris[first..first + n.count as usize]
                    .iter()
                    .enumerate()
                {
                    let (q, _) = tri.closest(p);
                    let d2 = (p - q).norm_squared();
                    if d2 < best.1 {
                        best = (first + i, d2);
                    }
                }
            } else {
                let (l, r) = (n.first as usize, n.first as usize + 1);
                let (dl, dr) = (self.nodes[l].dist2(p), self.nodes[r].dist2(p));
                let ((near, dn), (far, df)) = if dl <= dr {
                    ((l, dl), (r, dr))
                } else {
                    ((r, dr), (l, dl))
                };
                if dn < best.1 {
                    if df < best.1 {
                        stack[sp] = (far as u32, df);
                        sp += 1;
                    }
                    node = near;
                    continue;
                }
            }
            // Pop the next subtree that can still hold something closer.
            loop {
                if sp == 0 {
                    return best;
                }
                sp -= 1;
                let (next, d) = stack[sp];
                if d < best.1 {
                    node = next as usize;
                    break;
                }
            }
        }
    }
}

/// Build the subtree of node `at` over `order[..]` (triangle ids starting at `offset` in the
/// final order): bounds of the triangles, then a median split on the longest axis of the
/// centroids' bounds.
fn build(
    nodes: &mut Vec<Node>,
    at: usize,
    order: &mut [u32],
    offset: usize,
    tris: &[Tri],
    centroids: &[Vector3<f32>],
) {
    let (mut lo, mut hi) = (
        Vector3::repeat(f32::INFINITY),
        Vector3::repeat(f32::NEG_INFINITY),
    );
    let (mut clo, mut chi) = (lo, hi);
    for &t in order.iter() {
        let tri = &tris[t as usize];
        lo = lo.inf(&tri.a).inf(&tri.b).inf(&tri.c);
        hi = hi.sup(&tri.a).sup(&tri.b).sup(&tri.c);
        clo = clo.inf(&centroids[t as usize]);
        chi = chi.sup(&centroids[t as usize]);
    }
    nodes[at].lo = lo;
    nodes[at].hi = hi;
    if order.len() <= LEAF_SIZE {
        nodes[at].first = offset as u32;
        nodes[at].count = order.len() as u32;
        return;
    }
    let axis = (chi - clo).imax();
    let mid = order.len() / 2;
    order.select_nth_unstable_by(mid, |&x, &y| {
        centroids[x as usize][axis].total_cmp(&centroids[y as usize][axis])
    });
    let left = nodes.len();
    let empty = nodes[at];
    nodes.push(empty);
    nodes.push(empty);
    nodes[at].first = left as u32;
    nodes[at].count = 0;
    let (l, r) = order.split_at_mut(mid);
    build(nodes, left, l, offset, tris, centroids);
    build(nodes, left + 1, r, offset + mid, tris, centroids);
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::test_shapes::{cuboid, torus, uv_sphere};
    use crate::rng::Rng;

    fn box_sdf(p: &Vector3<f32>, h: &Vector3<f32>) -> f32 {
        let q = p.abs() - h;
        q.sup(&Vector3::zeros()).norm() + q.max().min(0.0)
    }

    fn random_point(rng: &mut Rng, r: f32) -> Point3<f32> {
        Point3::new(rng.range(-r, r), rng.range(-r, r), rng.range(-r, r))
    }

    /// The unsigned distance by brute force over all triangles.
    fn brute_force(sdf: &MeshSdf, p: &Point3<f32>) -> f32 {
        sdf.tris
            .iter()
            .map(|t| (p.coords - t.closest(&p.coords).0).norm())
            .fold(f32::INFINITY, f32::min)
    }

    #[test]
    fn unit_cube_matches_the_analytic_box() {
        let h = Vector3::new(0.5, 0.5, 0.5);
        let sdf = MeshSdf::new(&cuboid(h.x, h.y, h.z)).unwrap();
        let mut rng = Rng::new(7);
        for _ in 0..5000 {
            let p = random_point(&mut rng, 1.5);
            let (got, want) = (sdf.distance(&p), box_sdf(&p.coords, &h));
            // f32 arithmetic on coordinates below 2: a few ulps of 1.
            assert!((got - want).abs() < 2e-6, "{p:?}: {got} vs {want}");
        }
    }

    #[test]
    fn cube_signs_near_edges_and_vertices() {
        let h = Vector3::new(0.5, 0.5, 0.5);
        let sdf = MeshSdf::new(&cuboid(h.x, h.y, h.z)).unwrap();
        let mut rng = Rng::new(11);
        for _ in 0..2000 {
            // A point on an edge or at a corner, pushed a little in a random direction.
            let mut q = Vector3::new(
                rng.range(-0.5, 0.5),
                0.5 * if rng.chance(0.5) { 1.0 } else { -1.0 },
                0.5 * if rng.chance(0.5) { 1.0 } else { -1.0 },
            );
            if rng.chance(0.3) {
                q.x = 0.5 * q.x.signum();
            }
            let k = rng.below(3);
            q = Vector3::new(q[k], q[(k + 1) % 3], q[(k + 2) % 3]);
            let dir = random_point(&mut rng, 1.0).coords.normalize();
            let p = Point3::from(q + dir * rng.range(1e-4, 1e-2));
            let (got, want) = (sdf.distance(&p), box_sdf(&p.coords, &h));
            assert_eq!(got < 0.0, want < 0.0, "{p:?}: {got} vs {want}");
            assert!((got - want).abs() < 2e-6, "{p:?}: {got} vs {want}");
        }
    }

    #[test]
    fn sphere_within_tessellation_error() {
        let r = 0.5f32;
        let mesh = uv_sphere(r, 64, 128);
        assert!(mesh.triangles.len() > 16_000);
        // The mesh lies in the shell between the face planes' distances and r, so the mesh
        // distance differs from the sphere's by at most r − (closest face plane distance).
        let sag = mesh
            .triangles
            .iter()
            .map(|t| {
                let p = t.map(|i| mesh.vertices[i as usize].coords.cast::<f64>());
                let n = (p[1] - p[0]).cross(&(p[2] - p[0])).normalize();
                f64::from(r) - n.dot(&p[0])
            })
            .fold(0.0f64, f64::max) as f32;
        assert!(sag > 0.0 && sag < 5e-4, "{sag}");
        let sdf = MeshSdf::new(&mesh).unwrap();
        let mut rng = Rng::new(3);
        for _ in 0..5000 {
            let p = random_point(&mut rng, 1.0);
            let want = p.coords.norm() - r;
            let got = sdf.distance(&p);
            assert!((got - want).abs() <= sag + 2e-6, "{p:?}: {got} vs {want}");
        }
    }

    #[test]
    fn torus_bvh_agrees_with_brute_force_and_inside_test() {
        let (big_r, r) = (0.35f32, 0.12f32);
        let sdf = MeshSdf::new(&torus(big_r, r, 64, 32)).unwrap();
        let mut rng = Rng::new(5);
        for _ in 0..3000 {
            let p = random_point(&mut rng, 0.6);
            let got = sdf.distance(&p);
            let brute = brute_force(&sdf, &p);
            assert!((got.abs() - brute).abs() < 1e-6, "{p:?}: {got} vs {brute}");
            let analytic = ((p.x * p.x + p.z * p.z).sqrt() - big_r).hypot(p.y) - r;
            // Tessellation moves the surface by less than 2 mm here (sagitta of 64 × 32).
            assert!((got - analytic).abs() < 2e-3, "{p:?}: {got} vs {analytic}");
            if analytic.abs() > 2e-3 {
                assert_eq!(got < 0.0, analytic < 0.0, "{p:?}");
            }
        }
    }

    /// An L-shaped prism: the L `(0,0) (2,0) (2,1) (1,1) (1,2) (0,2)` extruded over `z ∈ [0,1]`.
    /// It has a reflex (concave) edge along `x = y = 1`.
    fn l_prism() -> Mesh {
        let l = [
            (0.0, 0.0),
            (2.0, 0.0),
            (2.0, 1.0),
            (1.0, 1.0),
            (1.0, 2.0),
            (0.0, 2.0),
        ];
        let mut vertices: Vec<Point3<f32>> =
            l.iter().map(|&(x, y)| Point3::new(x, y, 0.0)).collect();
        vertices.extend(l.iter().map(|&(x, y)| Point3::new(x, y, 1.0)));
        let cap = [[0, 1, 2], [0, 2, 3], [0, 3, 4], [0, 4, 5]];
        let mut triangles: Vec<[u32; 3]> =
            cap.iter().map(|t| [t[0] + 6, t[1] + 6, t[2] + 6]).collect();
        triangles.extend(cap.iter().map(|t| [t[0], t[2], t[1]]));
        for i in 0..6u32 {
            let j = (i + 1) % 6;
            triangles.push([i, j, j + 6]);
            triangles.push([i, j + 6, i + 6]);
        }
        Mesh::new(vertices, triangles)
    }

    fn inside_l(p: &Point3<f32>) -> bool {
        let bar = |x: f32, y: f32| (0.0..2.0).contains(&x) && (0.0..1.0).contains(&y);
        (0.0..1.0).contains(&p.z) && (bar(p.x, p.y) || bar(p.y, p.x))
    }

    #[test]
    fn concave_prism_signs_including_the_reflex_edge() {
        let sdf = MeshSdf::new(&l_prism()).unwrap();
        let mut rng = Rng::new(13);
        for _ in 0..3000 {
            let p = Point3::new(
                rng.range(-0.5, 2.5),
                rng.range(-0.5, 2.5),
                rng.range(-0.5, 1.5),
            );
            let got = sdf.distance(&p);
            assert!((got.abs() - brute_force(&sdf, &p)).abs() < 1e-6);
            assert_eq!(got < 0.0, inside_l(&p), "{p:?}: {got}");
        }
        // Around the reflex edge and its end vertices, at 1 mm.
        for k in 0..72 {
            let theta = (k as f32 + 0.5) * std::f32::consts::PI / 36.0;
            for z in [0.5f32, 1.0 - 1e-4, 1.0 + 1e-4, 1e-4] {
                let p = Point3::new(1.0 + 1e-3 * theta.cos(), 1.0 + 1e-3 * theta.sin(), z);
                let got = sdf.distance(&p);
                assert_eq!(got < 0.0, inside_l(&p), "{p:?}: {got}");
            }
        }
    }

    #[test]
    fn open_meshes_are_rejected() {
        let mut m = cuboid(0.5, 0.5, 0.5);
        m.triangles.pop();
        assert!(matches!(MeshSdf::new(&m), Err(MeshError::NotClosed(_))));
    }
}
