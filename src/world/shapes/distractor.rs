//! Clutter objects that belong to none of the six categories, for scenes: boxes, books, balls,
//! cones, rings (torus-like toys), pucks and stacking toys. Same frame and guarantees as a
//! [`Shape`](super::Shape): canonical (tight box centred, diagonal 1), closed mesh, agreeing SDF.

use super::primitives::{Keys, Normalised, Revolution, Slab, Solid, ball_profile, circle_profile};
use crate::mesh::Mesh;
use crate::rng::Rng;
use nalgebra::{Point3, Vector3};
use serde::{Deserialize, Serialize};
use std::fmt;

/// What a distractor is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum DistractorKind {
    Box,
    Book,
    Ball,
    Cone,
    Ring,
    Puck,
    Stack,
}

impl DistractorKind {
    /// All kinds.
    pub const ALL: [DistractorKind; 7] = [
        DistractorKind::Box,
        DistractorKind::Book,
        DistractorKind::Ball,
        DistractorKind::Cone,
        DistractorKind::Ring,
        DistractorKind::Puck,
        DistractorKind::Stack,
    ];

    /// Lower-case name.
    pub fn name(self) -> &'static str {
        match self {
            DistractorKind::Box => "box",
            DistractorKind::Book => "book",
            DistractorKind::Ball => "ball",
            DistractorKind::Cone => "cone",
            DistractorKind::Ring => "ring",
            DistractorKind::Puck => "puck",
            DistractorKind::Stack => "stack",
        }
    }
}

impl fmt::Display for DistractorKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// A clutter object in the canonical frame (y up, resting on its lowest face).
#[derive(Debug, Clone, PartialEq)]
pub struct Distractor {
    pub kind: DistractorKind,
    /// `distractor_<kind>`.
    pub name: String,
    /// Physical box diagonal (m).
    pub size_m: f32,
    /// Closed, consistently oriented mesh, canonical frame.
    pub mesh: Mesh,
    body: Normalised,
}

impl Distractor {
    /// Signed distance in the canonical frame (negative inside). Allocation-free.
    pub fn sdf(&self, p: &Point3<f32>) -> f32 {
        self.body.sdf(p)
    }

    /// Side lengths of the tight box (canonical units).
    pub fn extents(&self) -> Vector3<f32> {
        self.body.extents()
    }

    /// Up to `count` area-uniform random points on the outer surface (canonical frame).
    pub fn sample_surface(&self, rng: &mut Rng, count: usize) -> Vec<Point3<f32>> {
        self.body.sample_surface(&self.mesh, rng, count)
    }
}

fn rounded_cylinder(radius: f32, y0: f32, y1: f32, fillet: f32) -> Vec<[f32; 2]> {
    let mut k = Keys::new();
    k.sharp(0.0, y0)
        .round(radius, y0, fillet)
        .round(radius, y1, fillet)
        .sharp(0.0, y1);
    k.resolve(false)
}

/// A random clutter object, 4–30 cm across.
pub fn distractor(rng: &mut Rng) -> Distractor {
    let kind = DistractorKind::ALL[rng.below(DistractorKind::ALL.len())];
    let mut solid = Solid::new();
    let zero = Vector3::zeros();
    match kind {
        DistractorKind::Box => {
            let half = [
                rng.range(0.02, 0.12),
                rng.range(0.02, 0.12),
                rng.range(0.02, 0.12),
            ];
            let min = half.iter().copied().fold(f32::INFINITY, f32::min);
            let plan = min * rng.range(0.03, 0.3);
            solid.add(Slab::new(half, plan, plan * rng.range(0.3, 1.0)), zero);
        }
        DistractorKind::Book => {
            let w = rng.range(0.12, 0.25);
            let half = [
                0.5 * w,
                0.5 * rng.range(0.01, 0.05),
                0.5 * w * rng.range(0.65, 0.8),
            ];
            solid.add(Slab::new(half, 0.004, 0.002f32.min(half[1])), zero);
        }
        DistractorKind::Ball => {
            let r = rng.range(0.03, 0.12);
            solid.add(Revolution::new(ball_profile(0.0, r, 32)), zero);
        }
        DistractorKind::Cone => {
            let r = rng.range(0.03, 0.1);
            let h = rng.range(0.05, 0.25);
            let top = r * rng.range(0.0, 0.35);
            let mut k = Keys::new();
            k.sharp(0.0, 0.0).round(r, 0.0, 0.1 * r);
            if top > 0.05 * r {
                k.round(top, h, 0.3 * top).sharp(0.0, h);
            } else {
                k.sharp(0.0, h);
            }
            solid.add(Revolution::new(k.resolve(false)), zero);
        }
        DistractorKind::Ring => {
            let big = rng.range(0.03, 0.1);
            let small = big * rng.range(0.15, 0.45);
            solid.add(Revolution::new(circle_profile(big, 0.0, small, 32)), zero);
        }
        DistractorKind::Puck => {
            let r = rng.range(0.03, 0.1);
            let h = rng.range(0.01, 0.2);
            solid.add(
                Revolution::new(rounded_cylinder(r, 0.0, h, 0.1 * r.min(h))),
                zero,
            );
        }
        DistractorKind::Stack => {
            // Rings of shrinking radius on a peg, topped by a ball.
            let count = 2 + rng.below(4);
            let mut r = rng.range(0.035, 0.06);
            let mut y = 0.0;
            for _ in 0..count {
                let h = rng.range(0.012, 0.025);
                solid.add(
                    Revolution::new(rounded_cylinder(r, y, y + h, 0.45 * h)),
                    zero,
                );
                y += h * 0.92;
                r *= rng.range(0.75, 0.9);
            }
            let ball = r * rng.range(0.8, 1.1);
            solid.add(
                Revolution::new(ball_profile(y + 0.8 * ball, ball, 24)),
                zero,
            );
        }
    }
    let (body, mesh) = Normalised::new(solid);
    Distractor {
        kind,
        name: format!("distractor_{kind}"),
        size_m: body.raw_diagonal(),
        mesh,
        body,
    }
}
