//! Mesh simplification by quadric error metrics edge collapse (Garland & Heckbert, "Surface
//! simplification using quadric error metrics", SIGGRAPH 1997), for closed meshes.
//!
//! Every vertex carries the quadric `Q = Σ (nᵀp + d)²` of the planes of its original incident
//! faces (unweighted, so `Q(p)` is a sum of squared distances in the mesh's units², and
//! `√Q(p)` bounds the distance from `p` to each of those planes). Collapsing edge `uv` moves
//! `u` to the `p` that minimises `(Q_u + Q_v)(p)` (the 3 × 3 system `A p = −b`; where it is
//! singular or its solution lies far off the edge, the best of `u`, `v` and the midpoint),
//! removes `v` and the two triangles on the edge, and gives `u` the summed quadric. The
//! cheapest collapse is taken first from a binary heap; entries are invalidated lazily by a
//! per-vertex version stamp rather than removed.
//!
//! A collapse is refused when it would
//! - break the manifold: the vertices adjacent to both `u` and `v` must be exactly the two
//!   opposite corners of the edge's triangles (the link condition), and no vertex may be left
//!   with fewer than three neighbours (which also keeps a tetrahedron from folding flat);
//! - fold a face: every surviving triangle around the edge keeps its normal within
//!   `acos(MIN_NORMAL_COS)` of its old one and a non-zero area.
//!
//! So a closed, consistently oriented input stays closed and keeps its orientation.
//! Simplification stops at a target triangle count, or when the cheapest collapse left would
//! cost more than the error bound. The error reported is measured afterwards, not the quadric
//! cost: the largest distance from a vertex or face centroid of either mesh to the other
//! mesh's surface (a sampled, symmetric Hausdorff distance), via [`MeshSdf`].

use std::cmp::Ordering;
use std::collections::BinaryHeap;

use nalgebra::{Matrix3, Point3, Vector3};

use super::{Mesh, MeshError, MeshSdf};

/// A collapse must keep each surviving face's normal within acos(0.2) ≈ 78° of where it was:
/// this refuses flips (cos < 0) and near-folds, which would leave slivers that stand on edge.
const MIN_NORMAL_COS: f64 = 0.2;

/// The optimal position is used only within this many edge lengths of the edge's midpoint;
/// further out the quadric is nearly singular (flat or cylindrical neighbourhood) and the
/// solution is noise.
const MAX_OFFSET_EDGES: f64 = 1.0;

/// Where simplification stops.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SimplifyLimits {
    /// Stop once the mesh has at most this many triangles.
    pub target_triangles: usize,
    /// Stop before a collapse whose quadric error `√Q` exceeds this (the mesh's units).
    pub max_error: f32,
}

/// A simplified mesh and how far it is from the original.
#[derive(Debug, Clone, PartialEq)]
pub struct Simplified {
    /// Closed and oriented like the input; vertices renumbered, unused ones dropped.
    pub mesh: Mesh,
    /// The largest distance, in the mesh's units, from a vertex or face centroid of either
    /// mesh to the other's surface.
    pub max_error: f32,
}

/// Simplify a closed mesh by edge collapse until `limits` stops it (see the module docs).
///
/// # Errors
/// [`MeshError::NotClosed`] if `mesh` fails [`Mesh::check_closed`] (which also rejects
/// indices out of range, repeated corners, zero areas and non-finite coordinates).
pub fn simplify(mesh: &Mesh, limits: SimplifyLimits) -> Result<Simplified, MeshError> {
    let mut levels = simplify_levels(mesh, &[limits.target_triangles], limits.max_error)?;
    match levels.pop() {
        Some(level) => Ok(level),
        // Only when nothing could be collapsed: the input is its own simplification.
        None => Ok(Simplified {
            mesh: mesh.clone(),
            max_error: 0.0,
        }),
    }
}

/// One simplification run that keeps a snapshot at each of `targets` (triangle counts, in any
/// order): the mesh as it was when its count first fell to at most the target. If the run
/// stops early (at `max_error`, in the mesh's units, or with nothing left to collapse), the
/// targets not reached get one snapshot of the final mesh, unless it equals the last one. So
/// the result has strictly decreasing triangle counts, at most `targets.len()` entries, and is
/// empty only when no collapse at all was possible or allowed.
///
/// # Errors
/// As [`simplify`].
pub fn simplify_levels(
    mesh: &Mesh,
    targets: &[usize],
    max_error: f32,
) -> Result<Vec<Simplified>, MeshError> {
    mesh.check_closed()?;
    if !max_error.is_finite() || max_error < 0.0 {
        return Err(MeshError::Degenerate(format!(
            "the simplification error bound must be finite and non-negative, got {max_error}"
        )));
    }
    let mut targets = targets.to_vec();
    targets.sort_unstable_by(|a, b| b.cmp(a));
    targets.dedup();
    let original_sdf = MeshSdf::new(mesh)?;
    let mut state = Collapser::new(mesh);
    let max_cost = f64::from(max_error) * f64::from(max_error);
    let mut snapshots: Vec<Mesh> = Vec::new();
    let mut pending = targets.iter().peekable();
    let mut last_snapshot_at = mesh.triangles.len();
    while let Some(&&target) = pending.peek() {
        if state.live_triangles <= target {
            if state.live_triangles < last_snapshot_at {
                snapshots.push(state.snapshot());
                last_snapshot_at = state.live_triangles;
            }
            pending.next();
            continue;
        }
        if !state.collapse_cheapest(max_cost) {
            if state.live_triangles < last_snapshot_at {
                snapshots.push(state.snapshot());
            }
            break;
        }
    }
    snapshots
        .into_iter()
        .map(|simplified| {
            let max_error = measure_error(mesh, &original_sdf, &simplified)?;
            Ok(Simplified {
                mesh: simplified,
                max_error,
            })
        })
        .collect()
}

/// The sampled symmetric Hausdorff distance between `original` (with its SDF) and
/// `simplified`: the largest unsigned distance from a vertex or face centroid of one mesh to
/// the other's surface.
fn measure_error(
    original: &Mesh,
    original_sdf: &MeshSdf,
    simplified: &Mesh,
) -> Result<f32, MeshError> {
    let simplified_sdf = MeshSdf::new(simplified)?;
    let samples = |m: &Mesh| {
        let centroids = m.triangles.iter().map(|t| {
            let [a, b, c] = t.map(|i| m.vertices[i as usize].coords);
            Point3::from((a + b + c) / 3.0)
        });
        m.vertices
            .clone()
            .into_iter()
            .chain(centroids)
            .collect::<Vec<_>>()
    };
    let worst = |points: Vec<Point3<f32>>, sdf: &MeshSdf| {
        points
            .iter()
            .map(|p| sdf.distance(p).abs())
            .fold(0.0f32, f32::max)
    };
    Ok(worst(samples(original), &simplified_sdf).max(worst(samples(simplified), original_sdf)))
}

/// A symmetric 4 × 4 quadric `[A b; bᵀ c]`, stored as its upper triangle.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
struct Quadric {
    a: [f64; 6],
    b: [f64; 3],
    c: f64,
}

impl Quadric {
    /// The squared distance to the plane `n·p + d = 0` (`n` unit length).
    fn plane(n: Vector3<f64>, d: f64) -> Quadric {
        Quadric {
            a: [
                n.x * n.x,
                n.x * n.y,
                n.x * n.z,
                n.y * n.y,
                n.y * n.z,
                n.z * n.z,
            ],
            b: [n.x * d, n.y * d, n.z * d],
            c: d * d,
        }
    }

    fn add(&self, o: &Quadric) -> Quadric {
        let mut s = *self;
        for (x, y) in s.a.iter_mut().zip(&o.a) {
            *x += y;
        }
        for (x, y) in s.b.iter_mut().zip(&o.b) {
            *x += y;
        }
        s.c += o.c;
        s
    }

    fn matrix(&self) -> Matrix3<f64> {
        let a = &self.a;
        Matrix3::new(a[0], a[1], a[2], a[1], a[3], a[4], a[2], a[4], a[5])
    }

    /// `pᵀ A p + 2 bᵀ p + c`, clamped at 0 (rounding can take it slightly below).
    fn cost(&self, p: &Vector3<f64>) -> f64 {
        let b = Vector3::new(self.b[0], self.b[1], self.b[2]);
        (p.dot(&(self.matrix() * p)) + 2.0 * b.dot(p) + self.c).max(0.0)
    }

    /// The minimiser of the quadric if `A` is well-conditioned: `A p = −b`.
    fn minimiser(&self) -> Option<Vector3<f64>> {
        let m = self.matrix();
        // Relative to the scale of A (its entries are sums of unit-normal products), so the
        // test does not depend on how many planes were summed.
        let scale = m.norm();
        if scale == 0.0 || m.determinant().abs() <= 1e-9 * scale * scale * scale {
            return None;
        }
        let inv = m.try_inverse()?;
        Some(-(inv * Vector3::new(self.b[0], self.b[1], self.b[2])))
    }
}

/// A candidate collapse of `v` into `u` (the heap's order: cheapest first).
#[derive(Debug, Clone, Copy)]
struct Candidate {
    cost: f64,
    u: u32,
    v: u32,
    /// The vertices' versions when the candidate was computed; stale if either changed.
    stamp_u: u32,
    stamp_v: u32,
    position: Vector3<f64>,
}

impl PartialEq for Candidate {
    fn eq(&self, other: &Self) -> bool {
        self.cmp(other) == Ordering::Equal
    }
}

impl Eq for Candidate {}

impl PartialOrd for Candidate {
    fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
        Some(self.cmp(other))
    }
}

impl Ord for Candidate {
    /// Reversed cost (the heap is a max-heap), then the vertex ids so that runs replay bit for
    /// bit whatever the heap's internal order.
    fn cmp(&self, other: &Self) -> Ordering {
        other
            .cost
            .total_cmp(&self.cost)
            .then_with(|| other.u.cmp(&self.u))
            .then_with(|| other.v.cmp(&self.v))
    }
}

/// The working state of one simplification run.
struct Collapser {
    positions: Vec<Vector3<f64>>,
    quadrics: Vec<Quadric>,
    /// Per-vertex version; bumped when the vertex moves or its quadric changes.
    stamps: Vec<u32>,
    vertex_alive: Vec<bool>,
    triangles: Vec<[u32; 3]>,
    triangle_alive: Vec<bool>,
    /// Triangles around each vertex; may list dead triangles (skipped on use).
    incident: Vec<Vec<u32>>,
    live_triangles: usize,
    heap: BinaryHeap<Candidate>,
    /// Scratch for neighbour sets.
    ring_u: Vec<u32>,
    ring_v: Vec<u32>,
}

impl Collapser {
    /// Quadrics from the face planes and every edge's candidate; `mesh` passed `check_closed`.
    fn new(mesh: &Mesh) -> Collapser {
        let positions: Vec<Vector3<f64>> = mesh
            .vertices
            .iter()
            .map(|p| p.coords.cast::<f64>())
            .collect();
        let mut quadrics = vec![Quadric::default(); positions.len()];
        let mut incident = vec![Vec::new(); positions.len()];
        for (t, tri) in mesh.triangles.iter().enumerate() {
            let [a, b, c] = tri.map(|i| positions[i as usize]);
            let n = (b - a).cross(&(c - a));
            // check_closed guarantees a non-zero area.
            let n = n / n.norm();
            let q = Quadric::plane(n, -n.dot(&a));
            for &i in tri {
                quadrics[i as usize] = quadrics[i as usize].add(&q);
                incident[i as usize].push(t as u32);
            }
        }
        let n_vertices = positions.len();
        let mut state = Collapser {
            positions,
            quadrics,
            stamps: vec![0; n_vertices],
            vertex_alive: vec![true; n_vertices],
            triangles: mesh.triangles.clone(),
            triangle_alive: vec![true; mesh.triangles.len()],
            incident,
            live_triangles: mesh.triangles.len(),
            heap: BinaryHeap::new(),
            ring_u: Vec::new(),
            ring_v: Vec::new(),
        };
        // Each undirected edge once: a closed mesh has every edge as a→b in one triangle and
        // b→a in another; take the one with a < b.
        for t in 0..mesh.triangles.len() {
            let tri = mesh.triangles[t];
            for k in 0..3 {
                let (a, b) = (tri[k], tri[(k + 1) % 3]);
                if a < b {
                    state.push_candidate(a, b);
                }
            }
        }
        state
    }

    fn push_candidate(&mut self, u: u32, v: u32) {
        let (pu, pv) = (self.positions[u as usize], self.positions[v as usize]);
        let q = self.quadrics[u as usize].add(&self.quadrics[v as usize]);
        let mid = (pu + pv) * 0.5;
        let edge = (pv - pu).norm();
        let optimal = q
            .minimiser()
            .filter(|p| (p - mid).norm() <= MAX_OFFSET_EDGES * edge);
        let (position, cost) = match optimal {
            Some(p) => (p, q.cost(&p)),
            None => [pu, pv, mid].into_iter().map(|p| (p, q.cost(&p))).fold(
                (pu, f64::INFINITY),
                |best, c| if c.1 < best.1 { c } else { best },
            ),
        };
        self.heap.push(Candidate {
            cost,
            u,
            v,
            stamp_u: self.stamps[u as usize],
            stamp_v: self.stamps[v as usize],
            position,
        });
    }

    /// The distinct live neighbours of `v`, sorted, into `out`.
    fn ring(&self, v: u32, out: &mut Vec<u32>) {
        out.clear();
        for &t in &self.incident[v as usize] {
            if self.triangle_alive[t as usize] {
                out.extend(self.triangles[t as usize].iter().filter(|&&w| w != v));
            }
        }
        out.sort_unstable();
        out.dedup();
    }

    /// Take the cheapest allowed collapse costing at most `max_cost` (squared units). Returns
    /// false when none is left.
    fn collapse_cheapest(&mut self, max_cost: f64) -> bool {
        while let Some(c) = self.heap.pop() {
            if c.cost > max_cost {
                return false;
            }
            let (u, v) = (c.u as usize, c.v as usize);
            if !self.vertex_alive[u]
                || !self.vertex_alive[v]
                || self.stamps[u] != c.stamp_u
                || self.stamps[v] != c.stamp_v
            {
                continue;
            }
            if self.allowed(c.u, c.v, &c.position) {
                self.apply(c.u, c.v, c.position);
                return true;
            }
        }
        false
    }

    /// The link condition, the valence rule and the normal test of the module docs.
    fn allowed(&mut self, u: u32, v: u32, p: &Vector3<f64>) -> bool {
        let mut ring_u = std::mem::take(&mut self.ring_u);
        let mut ring_v = std::mem::take(&mut self.ring_v);
        self.ring(u, &mut ring_u);
        self.ring(v, &mut ring_v);
        let ok = self.link_ok(u, v, &ring_u, &ring_v) && self.normals_ok(u, v, p);
        self.ring_u = ring_u;
        self.ring_v = ring_v;
        ok
    }

    fn link_ok(&self, u: u32, v: u32, ring_u: &[u32], ring_v: &[u32]) -> bool {
        // The third corners of the triangles on edge uv.
        let mut opposite = [u32::MAX; 2];
        let mut n_edge = 0;
        for &t in &self.incident[u as usize] {
            let tri = self.triangles[t as usize];
            if self.triangle_alive[t as usize] && tri.contains(&v) {
                if n_edge == 2 {
                    return false;
                }
                opposite[n_edge] = tri.iter().copied().find(|&w| w != u && w != v).unwrap_or(u);
                n_edge += 1;
            }
        }
        if n_edge != 2 {
            return false;
        }
        let mut common = ring_u.iter().filter(|w| ring_v.binary_search(w).is_ok());
        let (Some(&a), Some(&b), None) = (common.next(), common.next(), common.next()) else {
            return false;
        };
        let (lo, hi) = (opposite[0].min(opposite[1]), opposite[0].max(opposite[1]));
        if (a, b) != (lo, hi) {
            return false;
        }
        // Valence after the collapse: u keeps the union minus u, v and the shared pair counted
        // once; each opposite corner loses one neighbour.
        let merged = ring_u.len() + ring_v.len() - 2 - 2;
        let valence = |w: u32| {
            let mut ring = Vec::new();
            self.ring(w, &mut ring);
            ring.len()
        };
        merged >= 3 && valence(lo) > 3 && valence(hi) > 3
    }

    /// Every triangle around `u` or `v` that survives the collapse keeps its orientation.
    fn normals_ok(&self, u: u32, v: u32, p: &Vector3<f64>) -> bool {
        for &w in &[u, v] {
            for &t in &self.incident[w as usize] {
                let tri = self.triangles[t as usize];
                if !self.triangle_alive[t as usize] || (tri.contains(&u) && tri.contains(&v)) {
                    continue;
                }
                let [a, b, c] = tri.map(|i| self.positions[i as usize]);
                let before = (b - a).cross(&(c - a));
                let moved = tri.map(|i| {
                    if i == w {
                        *p
                    } else {
                        self.positions[i as usize]
                    }
                });
                let after = (moved[1] - moved[0]).cross(&(moved[2] - moved[0]));
                let (nb, na) = (before.norm(), after.norm());
                // A zero-area result, or one tilted past the bound, is refused.
                if na <= 1e-12 * nb || before.dot(&after) < MIN_NORMAL_COS * nb * na {
                    return false;
                }
            }
        }
        true
    }

    /// Collapse `v` into `u` at `p` and queue `u`'s new edges.
    fn apply(&mut self, u: u32, v: u32, p: Vector3<f64>) {
        let (ui, vi) = (u as usize, v as usize);
        let from_v = std::mem::take(&mut self.incident[vi]);
        for &t in &from_v {
            let ti = t as usize;
            if !self.triangle_alive[ti] {
                continue;
            }
            if self.triangles[ti].contains(&u) {
                self.triangle_alive[ti] = false;
                self.live_triangles -= 1;
            } else {
                for i in &mut self.triangles[ti] {
                    if *i == v {
                        *i = u;
                    }
                }
                self.incident[ui].push(t);
            }
        }
        let alive = &self.triangle_alive;
        self.incident[ui].retain(|&t| alive[t as usize]);
        self.vertex_alive[vi] = false;
        self.positions[ui] = p;
        self.quadrics[ui] = self.quadrics[ui].add(&self.quadrics[vi]);
        self.stamps[ui] += 1;
        let mut ring = std::mem::take(&mut self.ring_u);
        self.ring(u, &mut ring);
        for &w in &ring {
            self.push_candidate(u, w);
        }
        self.ring_u = ring;
    }

    /// The live triangles and the vertices they use, renumbered in their original order.
    fn snapshot(&self) -> Mesh {
        let mut index = vec![u32::MAX; self.positions.len()];
        let mut vertices = Vec::new();
        for (i, p) in self.positions.iter().enumerate() {
            if self.vertex_alive[i]
                && self.incident[i]
                    .iter()
                    .any(|&t| self.triangle_alive[t as usize])
            {
                index[i] = vertices.len() as u32;
                vertices.push(Point3::from(p.cast::<f32>()));
            }
        }
        let triangles = self
            .triangles
            .iter()
            .zip(&self.triangle_alive)
            .filter(|(_, alive)| **alive)
            .map(|(t, _)| t.map(|i| index[i as usize]))
            .collect();
        Mesh::new(vertices, triangles)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::test_shapes::{cuboid, uv_sphere};

    /// Signed volume (positive for outward orientation).
    fn volume(m: &Mesh) -> f64 {
        m.triangles
            .iter()
            .map(|t| {
                let [a, b, c] = t.map(|i| m.vertices[i as usize].coords.cast::<f64>());
                a.dot(&b.cross(&c)) / 6.0
            })
            .sum()
    }

    /// The box `[-1, 1]³` with each face an `n × n` grid of quads: `12 n²` triangles.
    fn tessellated_cube(n: u32) -> Mesh {
        let mut mesh = Mesh::default();
        // Each face: origin corner and two in-plane axes whose cross product points outward.
        let faces: [([f32; 3], [f32; 3], [f32; 3]); 6] = [
            ([-1.0, -1.0, 1.0], [2.0, 0.0, 0.0], [0.0, 2.0, 0.0]),
            ([1.0, -1.0, -1.0], [-2.0, 0.0, 0.0], [0.0, 2.0, 0.0]),
            ([1.0, -1.0, 1.0], [0.0, 0.0, -2.0], [0.0, 2.0, 0.0]),
            ([-1.0, -1.0, -1.0], [0.0, 0.0, 2.0], [0.0, 2.0, 0.0]),
            ([-1.0, 1.0, 1.0], [2.0, 0.0, 0.0], [0.0, 0.0, -2.0]),
            ([-1.0, -1.0, -1.0], [2.0, 0.0, 0.0], [0.0, 0.0, 2.0]),
        ];
        for (o, du, dv) in faces {
            let (o, du, dv) = (Vector3::from(o), Vector3::from(du), Vector3::from(dv));
            let mut face = Mesh::default();
            for j in 0..=n {
                for i in 0..=n {
                    let p = o + du * (i as f32 / n as f32) + dv * (j as f32 / n as f32);
                    // Snap to the grid so that the faces' shared vertices are bit-equal.
                    let nf = n as f32;
                    face.vertices
                        .push(Point3::from(p.map(|c| (c * nf).round() / nf)));
                }
            }
            let id = |i: u32, j: u32| j * (n + 1) + i;
            for j in 0..n {
                for i in 0..n {
                    face.triangles
                        .push([id(i, j), id(i + 1, j), id(i + 1, j + 1)]);
                    face.triangles
                        .push([id(i, j), id(i + 1, j + 1), id(i, j + 1)]);
                }
            }
            mesh.append(&face);
        }
        // Weld the shared edge vertices (bit-equal after the snap).
        let mut welded: Vec<Point3<f32>> = Vec::new();
        let remap: Vec<u32> = mesh
            .vertices
            .iter()
            .map(|p| match welded.iter().position(|q| q == p) {
                Some(i) => i as u32,
                None => {
                    welded.push(*p);
                    welded.len() as u32 - 1
                }
            })
            .collect();
        let triangles = mesh
            .triangles
            .iter()
            .map(|t| t.map(|i| remap[i as usize]))
            .collect();
        Mesh::new(welded, triangles)
    }

    #[test]
    fn a_sphere_simplified_to_a_quarter_stays_close_to_the_sphere() {
        let sphere = uv_sphere(1.0, 40, 80);
        let n = sphere.triangles.len();
        let out = simplify(
            &sphere,
            SimplifyLimits {
                target_triangles: n / 4,
                max_error: 1.0,
            },
        )
        .unwrap();
        assert!(
            out.mesh.triangles.len() <= n / 4,
            "{}",
            out.mesh.triangles.len()
        );
        out.mesh.check_closed().unwrap();
        // The input's own chordal error: 40 rings, 80 segments; the sagitta of the longest
        // chord (an equatorial segment 2π/80) is 1 − cos(π/80) ≈ 7.7e-4, the quarter mesh's
        // edges are about twice as long, i.e. ≈ 4× the sagitta: 3e-3. Bound at 4e-3.
        let worst_radius = out
            .mesh
            .vertices
            .iter()
            .map(|p| (p.coords.norm() - 1.0).abs())
            .fold(0.0, f32::max);
        assert!(
            worst_radius < 4e-3,
            "vertex off the sphere by {worst_radius}"
        );
        assert!(out.max_error < 4e-3, "measured error {}", out.max_error);
        assert!(out.max_error > 0.0);
        // Orientation kept: the volume stays positive and close to the input's.
        let (v0, v1) = (volume(&sphere), volume(&out.mesh));
        assert!(v1 > 0.0 && (v1 - v0).abs() < 0.01 * v0, "{v0} → {v1}");
    }

    #[test]
    fn a_tessellated_box_collapses_to_a_few_triangles_without_error() {
        let cube = tessellated_cube(6);
        assert_eq!(cube.triangles.len(), 12 * 36);
        cube.check_closed().unwrap();
        let out = simplify(
            &cube,
            SimplifyLimits {
                target_triangles: 12,
                max_error: 1e-4,
            },
        )
        .unwrap();
        out.mesh.check_closed().unwrap();
        // Every collapse within a flat face or along a straight edge is free, down to the
        // minimal box of 12 triangles (its corners, rank-3 quadrics, cannot move for free).
        assert_eq!(out.mesh.triangles.len(), 12);
        // Only f32 rounding of the corners (the box is 2 units wide).
        assert!(out.max_error < 1e-6, "{}", out.max_error);
        assert!((volume(&out.mesh) - 8.0).abs() < 1e-4);
    }

    #[test]
    fn the_error_bound_stops_the_collapses() {
        let sphere = uv_sphere(1.0, 20, 40);
        let coarse = simplify(
            &sphere,
            SimplifyLimits {
                target_triangles: 0,
                max_error: 0.01,
            },
        )
        .unwrap();
        coarse.mesh.check_closed().unwrap();
        assert!(coarse.mesh.triangles.len() < sphere.triangles.len());
        // Quadric cost bounds the distance to the original planes; the measured distance to
        // the original surface can exceed it a little (planes extend past their faces).
        assert!(coarse.max_error < 0.02, "{}", coarse.max_error);
        // Without a bound the count goes down to a handful (a closed genus-0 mesh keeps ≥ 4).
        let tiny = simplify(
            &sphere,
            SimplifyLimits {
                target_triangles: 0,
                max_error: 10.0,
            },
        )
        .unwrap();
        tiny.mesh.check_closed().unwrap();
        assert!(
            tiny.mesh.triangles.len() < 40,
            "{}",
            tiny.mesh.triangles.len()
        );
        assert!(volume(&tiny.mesh) > 0.0);
    }

    #[test]
    fn levels_come_with_decreasing_counts_and_growing_errors() {
        let sphere = uv_sphere(1.0, 30, 60);
        let n = sphere.triangles.len();
        let levels = simplify_levels(&sphere, &[n / 8, n / 2, n / 4], 1.0).unwrap();
        assert_eq!(levels.len(), 3);
        for (level, target) in levels.iter().zip([n / 2, n / 4, n / 8]) {
            assert!(level.mesh.triangles.len() <= target);
            assert!(level.mesh.triangles.len() + 2 >= target);
            level.mesh.check_closed().unwrap();
        }
        assert!(levels[0].max_error <= levels[2].max_error);
    }

    #[test]
    fn a_minimal_box_cannot_collapse() {
        let cube = cuboid(1.0, 1.0, 1.0);
        let out = simplify(
            &cube,
            SimplifyLimits {
                target_triangles: 0,
                max_error: 10.0,
            },
        )
        .unwrap();
        out.mesh.check_closed().unwrap();
        assert!(out.mesh.triangles.len() >= 4);
        assert!(volume(&out.mesh) > 0.0);
    }

    #[test]
    fn bad_input_is_an_error_not_a_panic() {
        let limits = SimplifyLimits {
            target_triangles: 1,
            max_error: 1.0,
        };
        assert!(matches!(
            simplify(&Mesh::default(), limits),
            Err(MeshError::NotClosed(_))
        ));
        let mut open = cuboid(1.0, 1.0, 1.0);
        open.triangles.pop();
        assert!(matches!(
            simplify(&open, limits),
            Err(MeshError::NotClosed(_))
        ));
        let mut nan = cuboid(1.0, 1.0, 1.0);
        nan.vertices[0].x = f32::NAN;
        assert!(simplify(&nan, limits).is_err());
        let mut out_of_range = cuboid(1.0, 1.0, 1.0);
        out_of_range.triangles[0][0] = 99;
        assert!(simplify(&out_of_range, limits).is_err());
        let mut flat = cuboid(1.0, 1.0, 1.0);
        flat.map_vertices(|p| Point3::new(p.x, p.y, 0.0));
        assert!(simplify(&flat, limits).is_err());
        let bad_bound = SimplifyLimits {
            target_triangles: 1,
            max_error: f32::NAN,
        };
        assert!(matches!(
            simplify(&cuboid(1.0, 1.0, 1.0), bad_bound),
            Err(MeshError::Degenerate(_))
        ));
    }
}
