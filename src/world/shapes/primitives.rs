//! Solids with an exact triangle mesh and a signed distance each, and unions of them.
//!
//! Three primitives build every category:
//! - [`Revolution`]: a closed profile polygon in the meridian half-plane `(r, y)`, with
//!   `r = sqrt(x² + z²)`, swept about the y axis. Its signed distance is the 2D signed distance of
//!   `(r, y)` to the polygon, which is exact for a solid of revolution. Profile edges that lie on
//!   the axis (both ends at `r = 0`) are interior, not surface, and are skipped; profile points on
//!   the axis become poles of the mesh.
//! - [`Slab`]: a box whose vertical edges are rounded with a plan radius `rp` and whose other edges
//!   are rounded with `re ≤ rp` (the Minkowski sum of a rounded-rectangle prism and a ball). Its
//!   SDF is the exact one; its mesh sweeps the rounded edge profile around the inner rectangle.
//! - [`Tube`]: a rounded-rectangle cross-section swept along a polyline in the local x–y plane,
//!   with flat end caps (mug handles). Its SDF is the cross-section's 2D SDF evaluated at
//!   (in-plane distance to the path, z), a 1-Lipschitz bound that is exact away from the bends.
//!
//! A [`Solid`] is a union of posed parts: its SDF is the minimum of the parts' SDFs (exact
//! outside, a bound inside) and its mesh is the parts' closed meshes side by side, so internal
//! faces of interpenetrating parts stay in the mesh. [`Normalised`] maps a solid into the NOCS
//! canonical frame (tight box of the mesh centred at the origin, box diagonal 1).
//!
//! Mesh vertices lie on the analytic surface; chords between them stay within
//! [`MESH_TOLERANCE`] (relative to the solid's box diagonal) of it, which sets the segment counts.

use crate::mesh::Mesh;
use crate::rng::Rng;
use nalgebra::{Matrix3, Point3, Vector3};
use std::f32::consts::{FRAC_PI_2, PI, TAU};

/// Largest distance between a mesh chord and the analytic surface, as a fraction of the solid's
/// box diagonal. It sets the segment counts of every primitive.
pub(crate) const MESH_TOLERANCE: f32 = 5e-4;

/// Largest angle (rad) between consecutive samples of a fillet arc in a profile or path (10°).
/// Profiles are exact polygons, so this only sets how smooth fillets look.
const FILLET_STEP_RAD: f32 = 0.1745;

/// Shortest chord (m) of a fillet arc: tiny fillets get few segments (a 0.5 mm fillet is a
/// chamfer), which keeps triangle counts moderate. Profiles are built in metres.
const MIN_FILLET_CHORD_M: f32 = 6e-4;

/// Points closer than this (m, before normalisation) are merged when building polylines.
const MERGE_DIST: f32 = 1e-7;

type P2 = [f32; 2];

fn sub(a: P2, b: P2) -> P2 {
    [a[0] - b[0], a[1] - b[1]]
}
fn dot(a: P2, b: P2) -> f32 {
    a[0] * b[0] + a[1] * b[1]
}
fn cross(a: P2, b: P2) -> f32 {
    a[0] * b[1] - a[1] * b[0]
}
fn norm(a: P2) -> f32 {
    dot(a, a).sqrt()
}
fn unit(a: P2) -> P2 {
    let l = norm(a);
    if l > 0.0 {
        [a[0] / l, a[1] / l]
    } else {
        [0.0, 0.0]
    }
}

/// Drop consecutive points closer than [`MERGE_DIST`] (and the last one if it repeats the first
/// of a closed loop).
fn dedupe(points: &[P2], closed: bool) -> Vec<P2> {
    let mut out: Vec<P2> = Vec::with_capacity(points.len());
    for &p in points {
        if out.last().is_some_and(|&q| norm(sub(p, q)) < MERGE_DIST) {
            continue;
        }
        out.push(p);
    }
    if closed && out.len() > 1 && norm(sub(out[0], out[out.len() - 1])) < MERGE_DIST {
        out.pop();
    }
    out
}

/// Segments for a chord error of at most `tol` on an arc of radius `radius` spanning `angle`.
fn arc_segments(radius: f32, angle: f32, tol: f32) -> usize {
    if radius <= tol {
        return 1;
    }
    let half_step = (1.0 - tol / radius).clamp(-1.0, 1.0).acos().max(1e-4);
    ((angle / (2.0 * half_step)).ceil() as usize).max(1)
}

/// Round `n` up to a multiple of 4 within `[lo, hi]`.
fn multiple_of_4(n: usize, lo: usize, hi: usize) -> usize {
    (n.div_ceil(4) * 4).clamp(lo, hi)
}

/// A polyline given by key points, each with a fillet radius (0 = sharp corner).
#[derive(Debug, Clone, Default)]
pub(crate) struct Keys {
    points: Vec<P2>,
    radii: Vec<f32>,
}

impl Keys {
    pub(crate) fn new() -> Self {
        Keys::default()
    }

    /// A sharp key point.
    pub(crate) fn sharp(&mut self, x: f32, y: f32) -> &mut Self {
        self.round(x, y, 0.0)
    }

    /// A key point whose corner is replaced by a circular arc of `radius` (m), tangent to both
    /// neighbouring edges; the radius shrinks where the edges are too short for it.
    pub(crate) fn round(&mut self, x: f32, y: f32, radius: f32) -> &mut Self {
        self.points.push([x, y]);
        self.radii.push(if radius.is_finite() {
            radius.max(0.0)
        } else {
            0.0
        });
        self
    }

    /// The polyline with every rounded corner replaced by its arc. With `closed`, the keys form a
    /// loop and every key may be rounded; otherwise the first and last keys stay sharp.
    pub(crate) fn resolve(&self, closed: bool) -> Vec<P2> {
        let mut points = Vec::with_capacity(self.points.len());
        let mut radii = Vec::with_capacity(self.points.len());
        for (&p, &r) in self.points.iter().zip(&self.radii) {
            if points
                .last()
                .is_some_and(|&q: &P2| norm(sub(p, q)) < MERGE_DIST)
            {
                continue;
            }
            points.push(p);
            radii.push(r);
        }
        if closed && points.len() > 1 && norm(sub(points[0], points[points.len() - 1])) < MERGE_DIST
        {
            points.pop();
            radii.pop();
        }
        let n = points.len();
        if n < 3 {
            return points;
        }
        let neighbours = |i: usize| (points[(i + n - 1) % n], points[(i + 1) % n]);
        // Tangent length each rounded corner wants: radius · tan(turn / 2).
        let mut want = vec![0.0f32; n];
        let mut turn = vec![0.0f32; n];
        for i in 0..n {
            if !closed && (i == 0 || i == n - 1) {
                continue;
            }
            let (prev, next) = neighbours(i);
            let u1 = unit(sub(points[i], prev));
            let u2 = unit(sub(next, points[i]));
            let a = dot(u1, u2).clamp(-1.0, 1.0).acos();
            turn[i] = a;
            if radii[i] > 0.0 && a > 1e-3 && a < PI - 1e-3 {
                want[i] = radii[i] * (0.5 * a).tan();
            }
        }
        // Two corners never claim more than 99.9 % of the edge between them.
        let mut tangent = want.clone();
        let edges = if closed { n } else { n - 1 };
        for i in 0..edges {
            let j = (i + 1) % n;
            let l = norm(sub(points[j], points[i]));
            let s = want[i] + want[j];
            if s > 0.999 * l {
                let f = 0.999 * l / s;
                tangent[i] = tangent[i].min(want[i] * f);
                tangent[j] = tangent[j].min(want[j] * f);
            }
        }
        let mut out = Vec::with_capacity(n * 4);
        for i in 0..n {
            let t = tangent[i];
            if t <= 0.0 {
                out.push(points[i]);
                continue;
            }
            let (prev, next) = neighbours(i);
            let v = points[i];
            let u1 = unit(sub(v, prev));
            let u2 = unit(sub(next, v));
            let a = turn[i];
            let rho = t / (0.5 * a).tan();
            let s = if cross(u1, u2) >= 0.0 { 1.0 } else { -1.0 };
            let t1 = [v[0] - u1[0] * t, v[1] - u1[1] * t];
            let n1 = [-u1[1] * s, u1[0] * s];
            let c = [t1[0] + n1[0] * rho, t1[1] + n1[1] * rho];
            let a0 = (t1[1] - c[1]).atan2(t1[0] - c[0]);
            let by_angle = (a / FILLET_STEP_RAD).ceil() as usize;
            let by_length = (rho * a / MIN_FILLET_CHORD_M) as usize;
            let k = by_angle.min(by_length).max(1);
            for j in 0..=k {
                let ang = a0 + s * a * j as f32 / k as f32;
                out.push([c[0] + rho * ang.cos(), c[1] + rho * ang.sin()]);
            }
        }
        dedupe(&out, closed)
    }
}

/// A polygon edge with what the distance query needs, precomputed.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Seg {
    a: P2,
    d: P2,
    inv_len2: f32,
    /// Bounding box corners, for a cheap lower bound on the distance.
    lo: P2,
    hi: P2,
}

impl Seg {
    fn new(a: P2, b: P2) -> Self {
        let d = sub(b, a);
        let l2 = dot(d, d);
        Seg {
            a,
            d,
            inv_len2: if l2 > 0.0 { 1.0 / l2 } else { 0.0 },
            lo: [a[0].min(b[0]), a[1].min(b[1])],
            hi: [a[0].max(b[0]), a[1].max(b[1])],
        }
    }

    /// Squared distance from `q` to the segment's bounding box: a lower bound of [`Seg::dist2`].
    fn box_dist2(&self, q: P2) -> f32 {
        let dx = (self.lo[0] - q[0]).max(q[0] - self.hi[0]).max(0.0);
        let dy = (self.lo[1] - q[1]).max(q[1] - self.hi[1]).max(0.0);
        dx * dx + dy * dy
    }

    /// Squared distance from `q` to the segment.
    fn dist2(&self, q: P2) -> f32 {
        let w = sub(q, self.a);
        let t = (dot(w, self.d) * self.inv_len2).clamp(0.0, 1.0);
        let e = [w[0] - self.d[0] * t, w[1] - self.d[1] * t];
        dot(e, e)
    }
}

/// Does segment `p0`–`p1` properly intersect `q0`–`q1` (or touch it at an interior point)?
fn segments_intersect(p0: P2, p1: P2, q0: P2, q1: P2) -> bool {
    let d1 = cross(sub(p1, p0), sub(q0, p0));
    let d2 = cross(sub(p1, p0), sub(q1, p0));
    let d3 = cross(sub(q1, q0), sub(p0, q0));
    let d4 = cross(sub(q1, q0), sub(p1, q0));
    ((d1 > 0.0 && d2 < 0.0) || (d1 < 0.0 && d2 > 0.0))
        && ((d3 > 0.0 && d4 < 0.0) || (d3 < 0.0 && d4 > 0.0))
}

/// A closed profile polygon in `(r, y)` swept about the y axis.
///
/// Invariants (checked by [`Revolution::validate`]): counter-clockwise in `(r, y)` (material on
/// the left of the direction of travel), simple, `r ≥ 0`; either the first and last points lie on
/// the axis and no other does (a solid closed at both poles; the closing edge runs along the axis),
/// or no point does (a ring, e.g. a torus).
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Revolution {
    profile: Vec<P2>,
    /// The non-axis edges: the surface, and all the crossing test needs (a ray towards +r never
    /// meets an edge on the axis).
    segs: Vec<Seg>,
    r_max: f32,
    y_range: P2,
}

impl Revolution {
    /// A solid of revolution from its profile (see the type's invariants).
    pub(crate) fn new(profile: Vec<P2>) -> Self {
        let profile = dedupe(&profile, true);
        let n = profile.len();
        let mut segs = Vec::with_capacity(n);
        for i in 0..n {
            let a = profile[i];
            let b = profile[(i + 1) % n];
            if a[0] <= 0.0 && b[0] <= 0.0 {
                continue;
            }
            segs.push(Seg::new(a, b));
        }
        let r_max = profile.iter().map(|p| p[0]).fold(0.0, f32::max);
        let y_range = profile
            .iter()
            .fold([f32::INFINITY, f32::NEG_INFINITY], |acc, p| {
                [acc[0].min(p[1]), acc[1].max(p[1])]
            });
        Revolution {
            profile,
            segs,
            r_max,
            y_range,
        }
    }

    fn closed_loop(&self) -> bool {
        self.profile.iter().all(|p| p[0] > 0.0)
    }

    fn sdf(&self, p: &Point3<f32>) -> f32 {
        let q = [(p.x * p.x + p.z * p.z).sqrt(), p.y];
        let mut best = f32::INFINITY;
        let mut inside = false;
        // First the edges that span the query's height: they decide the inside test and usually
        // hold the nearest point, so the bound then skips most other edges.
        for s in &self.segs {
            let ay = s.a[1];
            let by = ay + s.d[1];
            if (ay > q[1]) != (by > q[1]) {
                let x = s.a[0] + s.d[0] * (q[1] - ay) / s.d[1];
                if q[0] < x {
                    inside = !inside;
                }
                best = best.min(s.dist2(q));
            }
        }
        for s in &self.segs {
            if s.box_dist2(q) < best {
                best = best.min(s.dist2(q));
            }
        }
        let d = best.sqrt();
        if inside { -d } else { d }
    }

    fn bounds(&self) -> (Point3<f32>, Point3<f32>) {
        (
            Point3::new(-self.r_max, self.y_range[0], -self.r_max),
            Point3::new(self.r_max, self.y_range[1], self.r_max),
        )
    }

    fn mesh(&self, tol: f32) -> Mesh {
        let segments = multiple_of_4(arc_segments(self.r_max, TAU, tol), 12, 128);
        let trig: Vec<(f32, f32)> = (0..segments)
            .map(|j| {
                let phi = TAU * j as f32 / segments as f32;
                (phi.cos(), phi.sin())
            })
            .collect();
        sweep(&self.profile, self.closed_loop(), segments, |r, y, out| {
            if r <= 0.0 {
                out.push(Point3::new(0.0, y, 0.0));
                1
            } else {
                out.extend(trig.iter().map(|&(c, s)| Point3::new(r * c, y, r * s)));
                segments
            }
        })
    }

    fn validate(&self) -> Result<(), String> {
        let p = &self.profile;
        let n = p.len();
        if n < 3 {
            return Err(format!("profile has {n} distinct points, needs at least 3"));
        }
        if let Some(q) = p.iter().find(|q| !(q[0].is_finite() && q[1].is_finite())) {
            return Err(format!("profile point {q:?} is not finite"));
        }
        if let Some(q) = p.iter().find(|q| q[0] < 0.0) {
            return Err(format!("profile point {q:?} has a negative radius"));
        }
        let on_axis: Vec<usize> = (0..n).filter(|&i| p[i][0] <= 0.0).collect();
        if !(on_axis.is_empty() || on_axis == [0, n - 1]) {
            return Err(format!(
                "profile touches the axis at points {on_axis:?}; only the first and last may"
            ));
        }
        let area2: f32 = (0..n).map(|i| cross(p[i], p[(i + 1) % n])).sum();
        if area2 <= 0.0 {
            return Err(format!(
                "profile is not counter-clockwise in (r, y) (twice its area is {area2:e})"
            ));
        }
        for i in 0..n {
            for j in i + 1..n {
                if j == i + 1 || (i == 0 && j == n - 1) {
                    continue;
                }
                if segments_intersect(p[i], p[(i + 1) % n], p[j], p[(j + 1) % n]) {
                    return Err(format!(
                        "profile edges {i} {:?}–{:?} and {j} {:?}–{:?} cross",
                        p[i],
                        p[(i + 1) % n],
                        p[j],
                        p[(j + 1) % n]
                    ));
                }
            }
        }
        Ok(())
    }
}

/// Mesh a profile swept around a base curve. `ring(r, y, out)` appends the vertices of the ring
/// of profile point `(r, y)` and returns their count: `n_full` for a full ring, or a divisor of
/// it for a collapsed one (1: a pole; 4: the corners of a slab's inner rectangle). Full-ring
/// vertex `j` of consecutive rings are joined; collapsed ring vertex `j · count / n_full` stands
/// in for full-ring vertex `j`. Triangles face outward when the profile runs counter-clockwise in
/// `(r, y)` and the ring angle increases from +x towards +z.
fn sweep(
    profile: &[P2],
    closed: bool,
    n_full: usize,
    mut ring: impl FnMut(f32, f32, &mut Vec<Point3<f32>>) -> usize,
) -> Mesh {
    let mut vertices = Vec::new();
    let mut rings = Vec::with_capacity(profile.len());
    for &[r, y] in profile {
        let start = vertices.len();
        let count = ring(r, y, &mut vertices);
        rings.push((start, count));
    }
    let at = |ring: (usize, usize), j: usize| (ring.0 + j * ring.1 / n_full) as u32;
    let n = profile.len();
    let edges = if closed { n } else { n.saturating_sub(1) };
    let mut triangles = Vec::new();
    for e in 0..edges {
        let a = rings[e];
        let b = rings[(e + 1) % n];
        if a.1 == 1 && b.1 == 1 {
            continue; // an edge on the axis: not surface
        }
        for j in 0..n_full {
            let j1 = (j + 1) % n_full;
            let (a0, a1, b0, b1) = (at(a, j), at(a, j1), at(b, j), at(b, j1));
            if a0 != a1 {
                triangles.push([a0, b0, a1]);
            }
            if b0 != b1 {
                triangles.push([b0, b1, a1]);
            }
        }
    }
    Mesh::new(vertices, triangles)
}

/// A box of half extents `half` (x, y, z) whose four vertical edges are rounded with the plan
/// radius `rp` and whose other edges with `re ≤ rp`, centred at the origin.
///
/// Invariants (checked by [`Slab::validate`]): `0 < re ≤ rp < min(hx, hz)`, `re ≤ hy`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Slab {
    half: [f32; 3],
    rp: f32,
    re: f32,
}

impl Slab {
    /// A slab; the radii are clamped into their valid ranges (see the type's invariants).
    pub(crate) fn new(half: [f32; 3], plan_radius: f32, edge_radius: f32) -> Self {
        let max_rp = 0.98 * half[0].min(half[2]);
        let rp = plan_radius.min(max_rp).max(0.0);
        let re = edge_radius.min(rp).min(half[1]).max(0.0);
        Slab { half, rp, re }
    }

    fn sdf(&self, p: &Point3<f32>) -> f32 {
        let [hx, hy, hz] = self.half;
        // Signed distance (x–z plane) to the inner rectangle the plan rounding is built on.
        let dx = p.x.abs() - (hx - self.rp);
        let dz = p.z.abs() - (hz - self.rp);
        let r = (dx.max(0.0).powi(2) + dz.max(0.0).powi(2)).sqrt() + dx.max(dz).min(0.0);
        // Rounded half-strip in (r, y): the edge profile.
        let qx = r - (self.rp - self.re);
        let qy = p.y.abs() - (hy - self.re);
        (qx.max(0.0).powi(2) + qy.max(0.0).powi(2)).sqrt() + qx.max(qy).min(0.0) - self.re
    }

    fn bounds(&self) -> (Point3<f32>, Point3<f32>) {
        let h = Vector3::from(self.half);
        (Point3::from(-h), Point3::from(h))
    }

    fn mesh(&self, tol: f32) -> Mesh {
        let [hx, hy, hz] = self.half;
        let (ex, ez) = (hx - self.rp, hz - self.rp);
        let r1 = self.rp - self.re;
        // Corner arcs of 90° in K steps, edge fillets of 90° in m steps; where both meet, their
        // chord errors add, so each gets half the tolerance.
        let k = arc_segments(self.rp, FRAC_PI_2, 0.5 * tol).clamp(1, 16);
        let m = arc_segments(self.re, FRAC_PI_2, 0.5 * tol).clamp(1, 16);
        let n_full = 4 * (k + 1);
        let centre = -(ex.min(ez)) - 1.0; // marks the cap centres in the profile
        let mut profile = vec![[centre, -hy]];
        for i in 0..=m {
            let psi = FRAC_PI_2 * i as f32 / m as f32;
            profile.push([
                r1 + self.re * psi.sin(),
                -hy + self.re - self.re * psi.cos(),
            ]);
        }
        for i in (0..=m).rev() {
            let psi = FRAC_PI_2 * i as f32 / m as f32;
            profile.push([r1 + self.re * psi.sin(), hy - self.re + self.re * psi.cos()]);
        }
        profile.push([centre, hy]);
        let profile = dedupe(&profile, false);
        let corners = [[ex, ez], [-ex, ez], [-ex, -ez], [ex, -ez]];
        sweep(&profile, false, n_full, |r, y, out| {
            if r < -1e-9 {
                out.push(Point3::new(0.0, y, 0.0));
                1
            } else if r <= 1e-9 {
                out.extend(corners.iter().map(|c| Point3::new(c[0], y, c[1])));
                4
            } else {
                for (c, centre) in corners.iter().enumerate() {
                    for i in 0..=k {
                        let theta = FRAC_PI_2 * (c as f32 + i as f32 / k as f32);
                        out.push(Point3::new(
                            centre[0] + r * theta.cos(),
                            y,
                            centre[1] + r * theta.sin(),
                        ));
                    }
                }
                n_full
            }
        })
    }

    fn validate(&self) -> Result<(), String> {
        let [hx, hy, hz] = self.half;
        if !(hx.is_finite() && hy.is_finite() && hz.is_finite() && hx > 0.0 && hy > 0.0 && hz > 0.0)
        {
            return Err(format!(
                "slab half extents {:?} must be finite and > 0",
                self.half
            ));
        }
        if !(self.re > 0.0 && self.re <= self.rp && self.rp < hx.min(hz) && self.re <= hy) {
            return Err(format!(
                "slab radii (plan {}, edge {}) must satisfy 0 < edge ≤ plan < min(hx, hz) and edge ≤ hy for half extents {:?}",
                self.rp, self.re, self.half
            ));
        }
        Ok(())
    }
}

/// The rounded-rectangle cross-section of a [`Tube`]: half extents `half_u` in the path's plane
/// and `half_v` along local z, corner radius `corner ≤ min(half_u, half_v)` (a circle when all
/// three are equal, a stadium when `corner = half_u < half_v`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Section {
    pub half_u: f32,
    pub half_v: f32,
    pub corner: f32,
}

impl Section {
    /// The exact 2D signed distance to the cross-section.
    fn sdf(&self, u: f32, v: f32) -> f32 {
        let qx = u.abs() - (self.half_u - self.corner);
        let qy = v.abs() - (self.half_v - self.corner);
        (qx.max(0.0).powi(2) + qy.max(0.0).powi(2)).sqrt() + qx.max(qy).min(0.0) - self.corner
    }
}

/// The exact SDF of the prism {cross-section} × {axial ≤ 0}, from the cross-section SDF `d` and
/// the signed axial distance `h` beyond the cap plane.
fn cap(d: f32, h: f32) -> f32 {
    d.max(h).min(0.0) + (d.max(0.0).powi(2) + h.max(0.0).powi(2)).sqrt()
}

/// A [`Section`] swept along a polyline in the local plane z = 0, with flat caps perpendicular to
/// the first and last segments.
///
/// Invariants (checked by [`Tube::validate`]): at least two distinct points; the path bends gently
/// enough that the swept section does not fold over (at every corner the in-plane half width times
/// tan(turn/2) fits into the adjacent segments).
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Tube {
    path: Vec<P2>,
    segs: Vec<Seg>,
    section: Section,
}

impl Tube {
    /// A tube along `path` (local x, y) with cross-section `section`.
    pub(crate) fn new(path: Vec<P2>, section: Section) -> Self {
        let path = dedupe(&path, false);
        let segs = path.windows(2).map(|w| Seg::new(w[0], w[1])).collect();
        Tube {
            path,
            segs,
            section,
        }
    }

    /// The centreline.
    #[cfg(test)]
    pub(crate) fn path(&self) -> &[P2] {
        &self.path
    }

    fn sdf(&self, p: &Point3<f32>) -> f32 {
        let q = [p.x, p.y];
        let n = self.segs.len();
        let mut best = f32::INFINITY;
        let mut ends = f32::INFINITY;
        for (i, s) in self.segs.iter().enumerate() {
            let (first, last) = (i == 0, i + 1 == n);
            if !(first || last) {
                if s.box_dist2(q) < best {
                    best = best.min(s.dist2(q));
                }
                continue;
            }
            // An end segment: a prism with a flat cap at the tube's end, so the cap plane bounds
            // it on both sides (beyond the cap the in-plane offset is measured perpendicularly).
            let w = sub(q, s.a);
            let t = dot(w, s.d) * s.inv_len2;
            let len = s.inv_len2.sqrt().recip();
            let beyond = (first && t < 0.0) || (last && t > 1.0);
            let d = if beyond {
                cross(w, s.d).abs() / len
            } else {
                s.dist2(q).sqrt()
            };
            let mut h = f32::NEG_INFINITY;
            if first {
                h = h.max(-t * len);
            }
            if last {
                h = h.max((t - 1.0) * len);
            }
            ends = ends.min(cap(self.section.sdf(d, p.z), h));
        }
        let body = if best.is_finite() {
            self.section.sdf(best.sqrt(), p.z)
        } else {
            f32::INFINITY
        };
        body.min(ends)
    }

    fn bounds(&self) -> (Point3<f32>, Point3<f32>) {
        let w = self.section.half_u;
        let (lo, hi) = self.path.iter().fold(
            ([f32::INFINITY; 2], [f32::NEG_INFINITY; 2]),
            |(lo, hi), p| {
                (
                    [lo[0].min(p[0]), lo[1].min(p[1])],
                    [hi[0].max(p[0]), hi[1].max(p[1])],
                )
            },
        );
        (
            Point3::new(lo[0] - w, lo[1] - w, -self.section.half_v),
            Point3::new(hi[0] + w, hi[1] + w, self.section.half_v),
        )
    }

    fn mesh(&self, tol: f32) -> Mesh {
        let sec = self.section;
        let count = multiple_of_4(arc_segments(sec.corner, TAU, tol), 8, 64);
        // Cross-section boundary, counter-clockwise in (u, v); no sample at a multiple of 90°,
        // so each sample's corner centre is unambiguous.
        let ring: Vec<P2> = (0..count)
            .map(|k| {
                let th = TAU * (k as f32 + 0.5) / count as f32;
                let (c, s) = (th.cos(), th.sin());
                [
                    c.signum() * (sec.half_u - sec.corner) + sec.corner * c,
                    s.signum() * (sec.half_v - sec.corner) + sec.corner * s,
                ]
            })
            .collect();
        let path = &self.path;
        let n = path.len();
        let mut vertices = Vec::with_capacity(n * count + 2);
        for i in 0..n {
            let d_in = if i > 0 {
                unit(sub(path[i], path[i - 1]))
            } else {
                unit(sub(path[1], path[0]))
            };
            let d_out = if i + 1 < n {
                unit(sub(path[i + 1], path[i]))
            } else {
                d_in
            };
            let t = unit([d_in[0] + d_out[0], d_in[1] + d_out[1]]);
            let normal = [-t[1], t[0]];
            // Mitre: keep the offset sides at the section's half width from both segments.
            let miter = 1.0 / dot(normal, [-d_in[1], d_in[0]]).max(0.2);
            for &[u, v] in &ring {
                vertices.push(Point3::new(
                    path[i][0] + u * miter * normal[0],
                    path[i][1] + u * miter * normal[1],
                    v,
                ));
            }
        }
        let start_centre = vertices.len() as u32;
        vertices.push(Point3::new(path[0][0], path[0][1], 0.0));
        vertices.push(Point3::new(path[n - 1][0], path[n - 1][1], 0.0));
        let idx = |i: usize, k: usize| (i * count + k % count) as u32;
        let mut triangles = Vec::with_capacity(2 * count * n);
        for i in 0..n - 1 {
            for k in 0..count {
                triangles.push([idx(i, k), idx(i, k + 1), idx(i + 1, k)]);
                triangles.push([idx(i, k + 1), idx(i + 1, k + 1), idx(i + 1, k)]);
            }
        }
        for k in 0..count {
            triangles.push([start_centre, idx(0, k + 1), idx(0, k)]);
            triangles.push([start_centre + 1, idx(n - 1, k), idx(n - 1, k + 1)]);
        }
        Mesh::new(vertices, triangles)
    }

    fn validate(&self) -> Result<(), String> {
        let s = self.section;
        if !(s.corner > 0.0
            && s.corner <= s.half_u.min(s.half_v)
            && s.half_u.is_finite()
            && s.half_v.is_finite())
        {
            return Err(format!(
                "tube section (half widths {}, {}, corner {}) needs 0 < corner ≤ both half widths",
                s.half_u, s.half_v, s.corner
            ));
        }
        let p = &self.path;
        let n = p.len();
        if n < 2 {
            return Err("tube path needs at least two distinct points".into());
        }
        if let Some(q) = p.iter().find(|q| !(q[0].is_finite() && q[1].is_finite())) {
            return Err(format!("tube path point {q:?} is not finite"));
        }
        // The mitred ring at corner i reaches half_u · tan(turn/2) along each adjacent segment;
        // neighbouring rings must not pass each other.
        let reach: Vec<f32> = (0..n)
            .map(|i| {
                if i == 0 || i + 1 == n {
                    return 0.0;
                }
                let u1 = unit(sub(p[i], p[i - 1]));
                let u2 = unit(sub(p[i + 1], p[i]));
                let a = dot(u1, u2).clamp(-1.0, 1.0).acos();
                s.half_u * (0.5 * a).tan()
            })
            .collect();
        for i in 0..n - 1 {
            let l = norm(sub(p[i + 1], p[i]));
            if reach[i] + reach[i + 1] >= l {
                return Err(format!(
                    "tube path bends too sharply for its half width {} near {:?}",
                    s.half_u, p[i]
                ));
            }
        }
        Ok(())
    }
}

/// One of the primitives.
#[derive(Debug, Clone, PartialEq)]
pub(crate) enum Primitive {
    Revolution(Revolution),
    Slab(Slab),
    Tube(Tube),
}

impl Primitive {
    fn sdf(&self, p: &Point3<f32>) -> f32 {
        match self {
            Primitive::Revolution(r) => r.sdf(p),
            Primitive::Slab(s) => s.sdf(p),
            Primitive::Tube(t) => t.sdf(p),
        }
    }

    fn bounds(&self) -> (Point3<f32>, Point3<f32>) {
        match self {
            Primitive::Revolution(r) => r.bounds(),
            Primitive::Slab(s) => s.bounds(),
            Primitive::Tube(t) => t.bounds(),
        }
    }

    fn mesh(&self, tol: f32) -> Mesh {
        match self {
            Primitive::Revolution(r) => r.mesh(tol),
            Primitive::Slab(s) => s.mesh(tol),
            Primitive::Tube(t) => t.mesh(tol),
        }
    }

    fn validate(&self) -> Result<(), String> {
        match self {
            Primitive::Revolution(r) => r.validate(),
            Primitive::Slab(s) => s.validate(),
            Primitive::Tube(t) => t.validate(),
        }
    }
}

impl From<Revolution> for Primitive {
    fn from(r: Revolution) -> Self {
        Primitive::Revolution(r)
    }
}
impl From<Slab> for Primitive {
    fn from(s: Slab) -> Self {
        Primitive::Slab(s)
    }
}
impl From<Tube> for Primitive {
    fn from(t: Tube) -> Self {
        Primitive::Tube(t)
    }
}

/// A primitive placed in the solid's frame: `p_solid = rotation · p_local + offset`.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Part {
    pub(crate) primitive: Primitive,
    rotation: Matrix3<f32>,
    offset: Vector3<f32>,
    /// [`Part::bounds`], cached for culling.
    aabb: (Point3<f32>, Point3<f32>),
}

impl Part {
    fn to_local(&self, p: &Point3<f32>) -> Point3<f32> {
        Point3::from(self.rotation.tr_mul(&(p - Point3::from(self.offset))))
    }

    fn sdf(&self, p: &Point3<f32>) -> f32 {
        self.primitive.sdf(&self.to_local(p))
    }

    /// Axis-aligned bounds in the solid's frame (exact for unrotated parts, conservative else).
    fn bounds(&self) -> (Point3<f32>, Point3<f32>) {
        let (lo, hi) = self.primitive.bounds();
        let c = (lo.coords + hi.coords) * 0.5;
        let h = (hi.coords - lo.coords) * 0.5;
        let centre = self.rotation * c + self.offset;
        let half = self.rotation.abs() * h;
        (Point3::from(centre - half), Point3::from(centre + half))
    }
}

/// A union of posed primitives.
#[derive(Debug, Clone, Default, PartialEq)]
pub(crate) struct Solid {
    pub(crate) parts: Vec<Part>,
}

impl Solid {
    pub(crate) fn new() -> Self {
        Solid::default()
    }

    /// Add a part translated by `offset`.
    pub(crate) fn add(
        &mut self,
        primitive: impl Into<Primitive>,
        offset: Vector3<f32>,
    ) -> &mut Self {
        self.add_posed(primitive, Matrix3::identity(), offset)
    }

    /// Add a part rotated by `rotation` (solid from local) and translated by `offset`.
    pub(crate) fn add_posed(
        &mut self,
        primitive: impl Into<Primitive>,
        rotation: Matrix3<f32>,
        offset: Vector3<f32>,
    ) -> &mut Self {
        let mut part = Part {
            primitive: primitive.into(),
            rotation,
            offset,
            aabb: (Point3::origin(), Point3::origin()),
        };
        part.aabb = part.bounds();
        self.parts.push(part);
        self
    }

    /// Signed distance (negative inside) to the union: the minimum over the parts. A part whose
    /// box is farther than the best value so far is skipped: its SDF is at least the distance to
    /// its box (every primitive's SDF bounds the distance to its solid from below only inside),
    /// so skipping never changes the result. Allocation-free.
    pub(crate) fn sdf(&self, p: &Point3<f32>) -> f32 {
        let mut best = f32::INFINITY;
        for part in &self.parts {
            let (lo, hi) = &part.aabb;
            let gap = (lo - p).sup(&(p - hi)).sup(&Vector3::zeros()).norm();
            if gap > 0.0 && gap >= best {
                continue;
            }
            best = best.min(part.sdf(p));
        }
        best
    }

    /// Axis-aligned bounds of the analytic solid (conservative for rotated parts); `None` for an
    /// empty solid.
    pub(crate) fn bounds(&self) -> Option<(Point3<f32>, Point3<f32>)> {
        self.parts
            .iter()
            .map(Part::bounds)
            .reduce(|(lo, hi), (l, h)| (lo.inf(&l), hi.sup(&h)))
    }

    /// The box diagonal of [`Solid::bounds`] (0 for an empty solid).
    pub(crate) fn diagonal(&self) -> f32 {
        self.bounds().map_or(0.0, |(lo, hi)| (hi - lo).norm())
    }

    /// Every part's primitive satisfies its invariants.
    pub(crate) fn validate(&self) -> Result<(), String> {
        if self.parts.is_empty() {
            return Err("the solid has no parts".into());
        }
        for (i, part) in self.parts.iter().enumerate() {
            part.primitive
                .validate()
                .map_err(|e| format!("part {i}: {e}"))?;
            let r = &part.rotation;
            if !(r.iter().all(|v| v.is_finite()) && part.offset.iter().all(|v| v.is_finite())) {
                return Err(format!("part {i}: pose is not finite"));
            }
        }
        Ok(())
    }

    /// The closed mesh of every part in the solid's frame, appended in part order, and the end
    /// of each part's triangle range.
    pub(crate) fn mesh(&self) -> (Mesh, Vec<usize>) {
        let tol = MESH_TOLERANCE * self.diagonal();
        let mut mesh = Mesh::default();
        let mut ends = Vec::with_capacity(self.parts.len());
        for part in &self.parts {
            let mut m = part.primitive.mesh(tol);
            m.map_vertices(|v| Point3::from(part.rotation * v.coords + part.offset));
            mesh.append(&m);
            ends.push(mesh.triangles.len());
        }
        (mesh, ends)
    }
}

/// A solid mapped into the NOCS canonical frame: `p_canonical = (p_solid − centre) / scale`,
/// where `centre` and `scale` are the centre and the diagonal of the mesh's tight box.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Normalised {
    solid: Solid,
    centre: Vector3<f32>,
    scale: f32,
    extents: Vector3<f32>,
    /// End of each part's triangle range in the mesh.
    part_ends: Vec<usize>,
}

impl Normalised {
    /// Mesh the solid and normalise it; returns the canonical mesh with the mapping.
    pub(crate) fn new(solid: Solid) -> (Normalised, Mesh) {
        let (mut mesh, part_ends) = solid.mesh();
        let (lo, hi) = mesh
            .bounds()
            .unwrap_or((Point3::origin(), Point3::new(1.0, 1.0, 1.0)));
        let centre = (lo.coords + hi.coords) * 0.5;
        let scale = (hi - lo).norm().max(f32::MIN_POSITIVE);
        mesh.map_vertices(|v| Point3::from((v.coords - centre) / scale));
        let extents = (hi - lo) / scale;
        (
            Normalised {
                solid,
                centre,
                scale,
                extents,
                part_ends,
            },
            mesh,
        )
    }

    fn to_solid(&self, p: &Point3<f32>) -> Point3<f32> {
        Point3::from(p.coords * self.scale + self.centre)
    }

    /// Signed distance in canonical units (negative inside).
    pub(crate) fn sdf(&self, p: &Point3<f32>) -> f32 {
        self.solid.sdf(&self.to_solid(p)) / self.scale
    }

    /// The analytic solid's parts.
    #[cfg(test)]
    pub(crate) fn parts(&self) -> &[Part] {
        &self.solid.parts
    }

    /// Every part satisfies its invariants.
    #[cfg(test)]
    pub(crate) fn validate(&self) -> Result<(), String> {
        self.solid.validate()
    }

    /// The tight box diagonal of the mesh before normalisation (solid units, m).
    pub(crate) fn raw_diagonal(&self) -> f32 {
        self.scale
    }

    /// Tight box side lengths in canonical units.
    pub(crate) fn extents(&self) -> Vector3<f32> {
        self.extents
    }

    /// The part whose mesh contains triangle `t`.
    pub(crate) fn part_of_triangle(&self, t: usize) -> usize {
        self.part_ends.partition_point(|&end| end <= t)
    }

    /// Is the canonical point `p` strictly inside any part other than `part`?
    pub(crate) fn inside_other_part(&self, p: &Point3<f32>, part: usize) -> bool {
        let q = self.to_solid(p);
        self.solid
            .parts
            .iter()
            .enumerate()
            .any(|(i, other)| i != part && other.sdf(&q) < 0.0)
    }

    /// Up to `count` area-uniform random points on the surface of the union, from `mesh` (this
    /// solid's canonical mesh): points on faces buried inside another part are rejected, so no
    /// internal face contributes. Gives fewer points only if almost all area is buried.
    pub(crate) fn sample_surface(
        &self,
        mesh: &Mesh,
        rng: &mut Rng,
        count: usize,
    ) -> Vec<Point3<f32>> {
        sample_area(mesh, rng, count, |p, t| {
            !self.inside_other_part(p, self.part_of_triangle(t))
        })
    }
}

/// Up to `count` area-uniform random points on `mesh`'s triangles, keeping those `keep(point,
/// triangle)` accepts (at most `20·count + 100` draws).
pub(crate) fn sample_area(
    mesh: &Mesh,
    rng: &mut Rng,
    count: usize,
    keep: impl Fn(&Point3<f32>, usize) -> bool,
) -> Vec<Point3<f32>> {
    let mut cumulative = Vec::with_capacity(mesh.triangles.len());
    let mut total = 0.0f64;
    for t in &mesh.triangles {
        let [a, b, c] = t.map(|i| mesh.vertices[i as usize]);
        total += f64::from((b - a).cross(&(c - a)).norm() * 0.5);
        cumulative.push(total);
    }
    let mut out = Vec::with_capacity(count);
    if total <= 0.0 {
        return out;
    }
    let mut attempts = 0usize;
    while out.len() < count && attempts < 20 * count + 100 {
        attempts += 1;
        let x = rng.uniform() * total;
        let t = cumulative
            .partition_point(|&c| c < x)
            .min(mesh.triangles.len() - 1);
        let [a, b, c] = mesh.triangles[t].map(|i| mesh.vertices[i as usize]);
        let (mut u, mut v) = (rng.uniform_f32(), rng.uniform_f32());
        if u + v > 1.0 {
            u = 1.0 - u;
            v = 1.0 - v;
        }
        let p = a + (b - a) * u + (c - a) * v;
        if keep(&p, t) {
            out.push(p);
        }
    }
    out
}

/// Rotation by `angle` (rad) about x (right-handed).
pub(crate) fn rot_x(angle: f32) -> Matrix3<f32> {
    let (s, c) = angle.sin_cos();
    Matrix3::new(1.0, 0.0, 0.0, 0.0, c, -s, 0.0, s, c)
}

/// Rotation by `angle` (rad) about z (right-handed).
pub(crate) fn rot_z(angle: f32) -> Matrix3<f32> {
    let (s, c) = angle.sin_cos();
    Matrix3::new(c, -s, 0.0, s, c, 0.0, 0.0, 0.0, 1.0)
}

/// A closed circular profile (for rings): centre `(r, y)`, radius `rho`, counter-clockwise.
pub(crate) fn circle_profile(r: f32, y: f32, rho: f32, steps: usize) -> Vec<P2> {
    (0..steps)
        .map(|i| {
            let a = TAU * i as f32 / steps as f32;
            [r + rho * a.cos(), y + rho * a.sin()]
        })
        .collect()
}

/// A half-circle profile from the south to the north pole (a ball of radius `rho` at height `y`).
pub(crate) fn ball_profile(y: f32, rho: f32, steps: usize) -> Vec<P2> {
    (0..=steps)
        .map(|i| {
            let a = -FRAC_PI_2 + PI * i as f32 / steps as f32;
            [
                if i == 0 || i == steps {
                    0.0
                } else {
                    rho * a.cos()
                },
                y + rho * a.sin(),
            ]
        })
        .collect()
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::world::shapes::{check_closed_oriented, signed_volume};

    /// Area-weighted random points on a mesh with their triangle index.
    pub(crate) fn surface_points(
        mesh: &Mesh,
        rng: &mut Rng,
        n: usize,
    ) -> Vec<(Point3<f32>, usize)> {
        let mut cumulative = Vec::new();
        let mut total = 0.0f64;
        for t in &mesh.triangles {
            let [a, b, c] = t.map(|i| mesh.vertices[i as usize]);
            total += f64::from((b - a).cross(&(c - a)).norm());
            cumulative.push(total);
        }
        (0..n)
            .map(|_| {
                let x = rng.uniform() * total;
                let t = cumulative
                    .partition_point(|&c| c < x)
                    .min(mesh.triangles.len() - 1);
                let [a, b, c] = mesh.triangles[t].map(|i| mesh.vertices[i as usize]);
                let (mut u, mut v) = (rng.uniform_f32(), rng.uniform_f32());
                if u + v > 1.0 {
                    u = 1.0 - u;
                    v = 1.0 - v;
                }
                (a + (b - a) * u + (c - a) * v, t)
            })
            .collect()
    }

    fn check_primitive(prim: Primitive, expected_volume: f32, rel_volume_tol: f32) {
        prim.validate().unwrap();
        let mut solid = Solid::new();
        solid.add(prim, Vector3::zeros());
        let tol = MESH_TOLERANCE * solid.diagonal();
        let (mesh, _) = solid.mesh();
        check_closed_oriented(&mesh).unwrap();
        let vol = signed_volume(&mesh) as f32;
        assert!(
            (vol - expected_volume).abs() <= rel_volume_tol * expected_volume,
            "volume {vol} vs {expected_volume}"
        );
        let mut rng = Rng::new(5);
        for (p, _) in surface_points(&mesh, &mut rng, 2000) {
            let d = solid.sdf(&p);
            assert!(
                d.abs() <= 1.05 * tol,
                "sdf {d} at surface point {p:?} (tol {tol})"
            );
        }
        // The analytic bounds contain the mesh, and are tight except where noted (a tube's
        // bounds ignore its flat caps).
        let (lo, hi) = mesh.bounds().unwrap();
        let (alo, ahi) = solid.bounds().unwrap();
        assert!((lo - alo).min() > -tol && (ahi - hi).min() > -tol);
        if !matches!(solid.parts[0].primitive, Primitive::Tube(_)) {
            assert!((lo - alo).norm() < 2.0 * tol && (hi - ahi).norm() < 2.0 * tol);
        }
    }

    #[test]
    fn fillets_are_tangent_arcs_of_the_asked_radius() {
        let mut k = Keys::new();
        k.sharp(0.0, 0.0).round(1.0, 0.0, 0.25).sharp(1.0, 1.0);
        let pts = k.resolve(false);
        // Every arc point is 0.25 from the centre (0.75, 0.25).
        let arc: Vec<_> = pts[1..pts.len() - 1].to_vec();
        assert!(arc.len() >= 9);
        for p in &arc {
            assert!((norm(sub(*p, [0.75, 0.25])) - 0.25).abs() < 1e-5, "{p:?}");
        }
        assert!((arc[0][0] - 0.75).abs() < 1e-6 && arc[0][1].abs() < 1e-6);
        // Too short edges shrink the radius instead of overshooting.
        let mut k = Keys::new();
        k.sharp(0.0, 0.0).round(0.1, 0.0, 5.0).sharp(0.1, 0.1);
        let pts = k.resolve(false);
        assert!(
            pts.iter()
                .all(|p| p[0] <= 0.1 + 1e-6 && p[1] <= 0.1 + 1e-6 && p[1] >= -1e-6)
        );
    }

    #[test]
    fn revolved_cylinder_mesh_and_sdf() {
        let (r, h) = (0.3, 0.8);
        let cyl = Revolution::new(vec![[0.0, 0.0], [r, 0.0], [r, h], [0.0, h]]);
        // Exact values of the SDF.
        assert!((cyl.sdf(&Point3::new(0.0, 0.4, 0.0)) + 0.3).abs() < 1e-6);
        assert!(
            (cyl.sdf(&Point3::new(0.0, 1.0, 0.5)) - (0.2f32.powi(2) + 0.2f32.powi(2)).sqrt()).abs()
                < 1e-6
        );
        assert!((cyl.sdf(&Point3::new(0.0, 0.4, -0.5)) - 0.2).abs() < 1e-6);
        let vol = PI * r * r * h;
        check_primitive(cyl.into(), vol, 0.01);
    }

    #[test]
    fn revolved_torus_is_a_closed_ring() {
        let (big, small) = (0.5, 0.15);
        let ring = Revolution::new(circle_profile(big, 0.0, small, 48));
        assert!(ring.validate().is_ok());
        assert!(ring.sdf(&Point3::origin()) > 0.3);
        assert!((ring.sdf(&Point3::new(0.5, 0.0, 0.0)) + small).abs() < 1e-3);
        check_primitive(ring.into(), 2.0 * PI * PI * big * small * small, 0.01);
    }

    #[test]
    fn bad_profiles_are_rejected() {
        let cw = Revolution::new(vec![[0.0, 1.0], [1.0, 1.0], [1.0, 0.0], [0.0, 0.0]]);
        assert!(cw.validate().unwrap_err().contains("counter-clockwise"));
        let bow = Revolution::new(vec![
            [0.0, 0.0],
            [1.0, 0.0],
            [0.2, 1.0],
            [1.0, 1.0],
            [0.3, 0.0],
            [0.0, 1.5],
        ]);
        assert!(bow.validate().is_err());
        let pinch = Revolution::new(vec![
            [0.0, 0.0],
            [1.0, 0.0],
            [0.0, 0.5],
            [1.0, 1.0],
            [0.0, 1.0],
        ]);
        assert!(pinch.validate().unwrap_err().contains("axis"));
    }

    #[test]
    fn slab_mesh_and_sdf() {
        let s = Slab::new([0.4, 0.1, 0.3], 0.08, 0.03);
        assert!((s.sdf(&Point3::new(0.0, 0.0, 0.0)) + 0.1).abs() < 1e-6);
        assert!((s.sdf(&Point3::new(0.0, 0.5, 0.0)) - 0.4).abs() < 1e-6);
        assert!((s.sdf(&Point3::new(0.9, 0.0, 0.0)) - 0.5).abs() < 1e-6);
        check_primitive(s.into(), slab_volume([0.4, 0.1, 0.3], 0.08, 0.03), 0.01);
        // Uniform rounding (plan radius = edge radius) is allowed.
        check_primitive(
            Slab::new([0.2, 0.2, 0.2], 0.05, 0.05).into(),
            slab_volume([0.2, 0.2, 0.2], 0.05, 0.05),
            0.01,
        );
    }

    /// Steiner's formula for the slab = K ⊕ ball(re), K the plan-rounded prism:
    /// V = V(K) + S(K)·re + M(K)·re² + 4/3·π·re³ with M the integrated mean curvature.
    fn slab_volume(half: [f32; 3], rp: f32, re: f32) -> f32 {
        let (ex, ey, ez, a) = (half[0] - rp, half[1] - re, half[2] - rp, rp - re);
        let area = 4.0 * ex * ez + 4.0 * (ex + ez) * a + PI * a * a;
        let perimeter = 4.0 * (ex + ez) + TAU * a;
        2.0 * ey * area
            + (2.0 * area + 2.0 * ey * perimeter) * re
            + (0.5 * PI * perimeter + TAU * ey) * re * re
            + 4.0 / 3.0 * PI * re.powi(3)
    }

    #[test]
    fn tube_mesh_and_sdf_agree_and_caps_are_flat() {
        let mut k = Keys::new();
        k.sharp(0.0, 0.5)
            .round(0.4, 0.5, 0.2)
            .round(0.4, -0.5, 0.2)
            .sharp(0.0, -0.5);
        let path = k.resolve(false);
        let section = Section {
            half_u: 0.05,
            half_v: 0.08,
            corner: 0.05,
        };
        let tube = Tube::new(path, section);
        tube.validate().unwrap();
        // On the centreline: −half_u; beyond the start cap (at x < 0): flat, not round.
        assert!((tube.sdf(&Point3::new(0.4, 0.0, 0.0)) + 0.05).abs() < 1e-5);
        assert!((tube.sdf(&Point3::new(-0.1, 0.5, 0.0)) - 0.1).abs() < 1e-5);
        assert!((tube.sdf(&Point3::new(-0.1, 0.5 + 0.05, 0.0)) - 0.1).abs() < 1e-5);
        let len: f32 = tube.path().windows(2).map(|w| norm(sub(w[1], w[0]))).sum();
        let area = 4.0 * 0.05 * 0.08 - (4.0 - PI) * 0.05 * 0.05;
        // The section is small against the solid's diagonal, so its chords lose about 1 % of area.
        check_primitive(tube.into(), area * len, 0.02);
    }

    #[test]
    fn posed_parts_transform_mesh_and_sdf_alike() {
        let mut solid = Solid::new();
        let cyl = Revolution::new(vec![[0.0, 0.0], [0.1, 0.0], [0.1, 0.5], [0.0, 0.5]]);
        solid.add_posed(cyl, rot_x(FRAC_PI_2), Vector3::new(0.2, 0.0, 0.0));
        // Local +y maps to +z.
        assert!((solid.sdf(&Point3::new(0.2, 0.0, 0.25)) + 0.1).abs() < 1e-6);
        assert!((solid.sdf(&Point3::new(0.2, 0.0, 0.7)) - 0.2).abs() < 1e-6);
        let (mesh, ends) = solid.mesh();
        assert_eq!(ends, vec![mesh.triangles.len()]);
        check_closed_oriented(&mesh).unwrap();
        assert!(signed_volume(&mesh) > 0.0);
        let (lo, hi) = mesh.bounds().unwrap();
        assert!(
            (lo.z - 0.0).abs() < 1e-6 && (hi.z - 0.5).abs() < 1e-6 && (hi.x - 0.3).abs() < 1e-6
        );
    }

    /// The culling in [`Solid::sdf`] (part boxes) and [`Revolution::sdf`] (edge boxes) must give
    /// exactly the plain minimum over every part and edge.
    #[test]
    fn culling_does_not_change_the_sdf() {
        use crate::category::Category;
        use crate::world::shapes::{Split, instance};
        fn plain(part: &Part, p: &Point3<f32>) -> f32 {
            let q = part.to_local(p);
            match &part.primitive {
                Primitive::Revolution(r) => {
                    let qq = [(q.x * q.x + q.z * q.z).sqrt(), q.y];
                    let d = r
                        .segs
                        .iter()
                        .map(|s| s.dist2(qq))
                        .fold(f32::INFINITY, f32::min)
                        .sqrt();
                    if r.sdf(&q) < 0.0 { -d } else { d }
                }
                other => other.sdf(&q),
            }
        }
        let mut rng = Rng::new(12);
        for c in Category::ALL {
            let shape = instance(c, Split::Train, 3);
            let solid = &shape.solid_body().solid;
            let (lo, hi) = solid.bounds().unwrap();
            for _ in 0..3000 {
                let t = Vector3::new(
                    rng.range(-0.2, 1.2),
                    rng.range(-0.2, 1.2),
                    rng.range(-0.2, 1.2),
                );
                let p = Point3::from(lo.coords + (hi - lo).component_mul(&t));
                let expected = solid
                    .parts
                    .iter()
                    .map(|part| plain(part, &p))
                    .fold(f32::INFINITY, f32::min);
                assert_eq!(solid.sdf(&p), expected, "{c} at {p}");
            }
        }
    }
}
