//! Procedural category shapes in the NOCS canonical frame, each with a signed distance function
//! that agrees with its mesh, and the seeded train / validation / test instance splits.
//!
//! # Frame and units
//!
//! Every [`Shape`] is in the NOCS canonical frame: the tight box of its mesh is centred at the
//! origin, y is up, and the box diagonal is exactly 1. Bottle, bowl and can are solids of
//! revolution about y. The physical size (box diagonal in metres) is kept apart in
//! [`Shape::size_m`], as in a pose (`p_camera = R · (size_m · p_object) + t`). The lengths inside
//! [`ShapeParams`] are metres at that natural size; the canonical shape does not depend on them
//! beyond their ratios.
//!
//! Category-specific orientation (documented here once, used by scenes and the tracker):
//! - **camera**: the lens axis points along **+z** (the camera looks along +z), y up; the hand
//!   grip is on the **−x** side (the right hand of a user standing behind it at −z).
//! - **laptop**: the base lies in the x–z plane (y up); the hinge runs along x at the base's back
//!   edge (**−z**); the user sits at **+z** and the open screen faces +z.
//! - **mug**: the handle is on the **+x** side, in the x–y plane.
//!
//! # Meshes and signed distances
//!
//! Each instance is a union of parts (module `primitives`): surfaces of revolution from a profile
//! polygon, rounded slabs and swept tubes. Each part has a closed, consistently oriented mesh
//! (counter-clockwise seen from outside) whose vertices lie on its analytic surface, and an
//! analytic signed distance (exact, or a 1-Lipschitz bound that is exact near the surface). The
//! instance's mesh is the parts' meshes side by side (parts may interpenetrate; their buried faces
//! stay in the mesh), its SDF the minimum of theirs. Use [`Shape::sample_surface`] for points on
//! the true outer surface. Chords deviate from the analytic surface by at most 5·10⁻⁴ of the box
//! diagonal, so `|sdf| ≲ 5·10⁻⁴` on every non-buried face.
//!
//! # How the shapes vary (per instance, all drawn from the instance's seed)
//!
//! Every length is drawn from a range, so proportions vary continuously within each family;
//! families and optional features are drawn with the probabilities given. Draws whose box
//! diagonal falls outside the category's size range ([`size_range_m`]) are redrawn (3–6 % of
//! draws), so sizes follow the families' natural spread inside the range.
//!
//! - **bottle** (box diagonal 0.2–0.38 m). *Water* (45 %): body radius 30–45 mm, shoulder at
//!   12–23 cm, round, sloping (S-curve) or conical shoulder 0.7–1.5 × the radius tall, foot tapered
//!   to 88–100 % of the radius, grip waist (35 %), short neck (radius 10.5–14.5 mm) with a support
//!   ring (80 %), screw cap 11–20 mm tall (90 %) or an open mouth. *Wine* (30 %): radius 35–42 mm,
//!   Bordeaux (round shoulder, neck 7–9.5 cm) or Burgundy (long sloping shoulder, neck 5–7.5 cm), a
//!   punt 10–25 mm deep, a foil capsule 3–5 cm long (60 %) or an open mouth with a bead lip.
//!   *Sauce* (25 %): radius 27–36 mm, stepped, conical or round shoulder, a wide neck (11–18 mm)
//!   1–4 cm long, a flip cap 2–3.5 cm tall and up to 92 % of the body radius, waist (25 %).
//! - **bowl** (0.15–0.3 m): rim radius 55–92 mm, height 0.4–1.05 × the rim radius; the wall is
//!   conical (base 0.35–0.55 × the rim radius), round (elliptic; base 0.25–0.5 ×: near
//!   hemispherical) or flat-bottomed with steep walls (superellipse exponent 2.5–3.5, base
//!   0.45–0.7 ×), each a third of the time; wall 2.5–8 mm (the same thickness all along), bottom
//!   1–1.8 × the wall; rim plain (rounded), a flat flange 4–15 mm wide or a rolled bead (a third
//!   each); a foot ring 4–10 mm tall (60 %).
//! - **camera** (0.12–0.22 m). *Compact* (35 %): body 95–115 mm wide, 0.55–0.65 × as tall, 22–35 mm
//!   deep, a telescoping lens of 2–3 shrinking sections (radius 17–24 mm, 12–30 mm long) off to
//!   the +x side, a small grip (50 %), a flash housing (40 %). *Mirrorless* (35 %): 110–130 mm
//!   wide, 33–50 mm deep, a lens of 1–3 sections (radius 25–33 mm, 25–65 mm long), a small or
//!   large grip (75 %), a viewfinder hump (60 %). *DSLR* (30 %): 120–135 mm wide, 0.68–0.78 × as
//!   tall, 45–65 mm deep, a 2–3 section zoom (radius 30–37 mm, 35–65 mm long), a flared hood
//!   (35 %), a large grip, a prism hump. All: plan and edge rounding, a recessed front element,
//!   a mode dial and a shutter button on top.
//! - **can** (0.12–0.24 m). *Soda* (35 %): radius 31–34 mm, 9–17 cm tall, necked in by 4–7 mm at
//!   the top, a domed base on a standing ring with a tapered foot, the lid 4–7 mm below the seam.
//!   *Slim* (15 %): radius 26–30 mm, 13–17 cm tall. *Food tin* (35 %): radius 35–52 mm, 1.4–3.2 ×
//!   as tall, seams sticking out 1–2.5 mm at both ends around recessed lids, 3–12 beads (75 %).
//!   *Paint can* (15 %): radius 50–65 mm, 9–14 cm tall, a tall lid rim (6–12 mm).
//! - **laptop** (0.4–0.6 m): base 29–38 cm wide, depth 0.64–0.72 × the width, 12–24 mm thick; lid
//!   4–9 mm thick and 95–100 % of the base depth, open 70°–135°; plan corner radius 4–15 mm, edge
//!   rounding 20–80 % of half the thickness; a hinge barrel (50 %) and rubber feet (50 %).
//! - **mug** (0.12–0.2 m): bottom radius 30–46 mm, 7–12 cm tall, a straight, tapered (top 0.8–1.25
//!   × the bottom) or barrel (bulge −6 % to +12 %) cup, a third each; wall 3–7 mm, bottom 3.5–18 mm,
//!   a base recess (50 %), a rim bead (25 %). The handle (on +x) is a round loop (torus arc), a D,
//!   a squared loop or a tall ear (a quarter each), with a round (radius 4–6.5 mm), flat-oval or
//!   rounded-rectangle section (3–5 mm thick, 1.3–2.5 × as wide), attached at 70–90 % and 10–38 %
//!   of the height, reaching 16–35 mm out with a finger gap of at least 12 mm.
//!
//! # Splits
//!
//! [`instance`] is the only way to get split instances: it seeds each one from a private split
//! seed, the category, the [`Split`] and the index, so the train, validation and test streams never
//! coincide and every index replays bit for bit. Training code must draw only `Split::Train` (and
//! `Split::Val` for validation); the benchmark suites use `Split::Test`. [`generate`] draws from a
//! caller's generator (e.g. for quick experiments), [`canonical`] is one fixed, typical instance per
//! category that belongs to no split.

pub mod bottle;
pub mod bowl;
pub mod camera;
pub mod can;
pub mod distractor;
pub mod laptop;
pub mod mug;
pub(crate) mod primitives;
pub mod splits;

pub use bottle::BottleParams;
pub use bowl::BowlParams;
pub use camera::CameraParams;
pub use can::CanParams;
pub use distractor::{Distractor, DistractorKind, distractor};
pub use laptop::LaptopParams;
pub use mug::MugParams;
pub use splits::{Split, instance};

use crate::category::Category;
use crate::mesh::{Mesh, MeshError, MeshSdf, UpAxis};
use crate::rng::Rng;
use nalgebra::{Point3, Vector3};
use primitives::{Normalised, Solid};
use serde::{Deserialize, Serialize};
use std::collections::HashMap;

/// The parameters of one instance, per category (lengths in metres at the natural size).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ShapeParams {
    Bottle(BottleParams),
    Bowl(BowlParams),
    Camera(CameraParams),
    Can(CanParams),
    Laptop(LaptopParams),
    Mug(MugParams),
}

impl ShapeParams {
    /// The category these parameters describe.
    pub fn category(&self) -> Category {
        match self {
            ShapeParams::Bottle(_) => Category::Bottle,
            ShapeParams::Bowl(_) => Category::Bowl,
            ShapeParams::Camera(_) => Category::Camera,
            ShapeParams::Can(_) => Category::Can,
            ShapeParams::Laptop(_) => Category::Laptop,
            ShapeParams::Mug(_) => Category::Mug,
        }
    }

    /// The analytic solid, in metres, in the category's orientation (not yet normalised).
    fn solid(&self) -> Solid {
        match self {
            ShapeParams::Bottle(p) => bottle::build(p),
            ShapeParams::Bowl(p) => bowl::build(p),
            ShapeParams::Camera(p) => camera::build(p),
            ShapeParams::Can(p) => can::build(p),
            ShapeParams::Laptop(p) => laptop::build(p),
            ShapeParams::Mug(p) => mug::build(p),
        }
    }

    /// Field-level checks (finite, positive, ordered), before building.
    fn check(&self) -> Result<(), String> {
        match self {
            ShapeParams::Bottle(p) => p.check(),
            ShapeParams::Bowl(p) => p.check(),
            ShapeParams::Camera(p) => p.check(),
            ShapeParams::Can(p) => p.check(),
            ShapeParams::Laptop(p) => p.check(),
            ShapeParams::Mug(p) => p.check(),
        }
    }

    fn random(category: Category, rng: &mut Rng) -> ShapeParams {
        match category {
            Category::Bottle => ShapeParams::Bottle(bottle::random(rng)),
            Category::Bowl => ShapeParams::Bowl(bowl::random(rng)),
            Category::Camera => ShapeParams::Camera(camera::random(rng)),
            Category::Can => ShapeParams::Can(can::random(rng)),
            Category::Laptop => ShapeParams::Laptop(laptop::random(rng)),
            Category::Mug => ShapeParams::Mug(mug::random(rng)),
        }
    }
}

/// Why parameters could not be turned into a shape.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ShapeError {
    /// A field is out of range, or the fields together describe no valid solid (e.g. a neck wider
    /// than the body); `what` names the field or the part.
    #[error("{category} shape parameters: {what}")]
    InvalidParams { category: Category, what: String },
    /// The requested physical size is not a finite positive number of metres.
    #[error("shape size_m must be finite and > 0, got {0}")]
    InvalidSize(f32),
    #[error("mesh `{name}`: {what}")]
    InvalidMesh { name: String, what: String },
    #[error(
        "mesh `{name}`: its box diagonal is {size_m} m, outside the [{}, {}] m of a tabletop object (are its units not metres?)",
        USER_MESH_SIZE_M.0, USER_MESH_SIZE_M.1
    )]
    MeshSize { name: String, size_m: f32 },
}

/// The physical box diagonal (m) range the generator draws each category's instances in.
pub fn size_range_m(category: Category) -> (f32, f32) {
    match category {
        Category::Bottle => (0.2, 0.38),
        Category::Bowl => (0.15, 0.3),
        Category::Camera => (0.12, 0.22),
        Category::Can => (0.12, 0.24),
        Category::Laptop => (0.4, 0.6),
        Category::Mug => (0.12, 0.2),
    }
}

/// One instance of a category: canonical mesh, signed distance and where it came from (the
/// generator's parameters, or a user's mesh file).
#[derive(Debug, Clone, PartialEq)]
pub struct Shape {
    /// The category.
    pub category: Category,
    /// A name for files and logs, e.g. `mug_test_002`.
    pub name: String,
    /// Physical box diagonal in metres (the NOCS scale of the instance).
    pub size_m: f32,
    /// Closed, consistently oriented (counter-clockwise seen from outside) mesh in the canonical
    /// frame (tight box centred at the origin, diagonal 1). Parts may interpenetrate. A user's
    /// mesh ([`Shape::from_mesh`]) is as the file gave it, normalised the same way.
    pub mesh: Mesh,
    body: Body,
}

/// What a [`Shape`]'s distances and samples come from.
#[derive(Debug, Clone)]
enum Body {
    /// A generated solid and the parameters it was built from.
    Solid(Box<ShapeParams>, Normalised),
    /// A user's mesh: the tight box's sides, and the mesh's signed distance when it is closed.
    Mesh {
        extents: Vector3<f32>,
        sdf: Option<std::sync::Arc<MeshSdf>>,
    },
}

impl PartialEq for Body {
    /// Generated solids compare by their parameters; a user's mesh by its box (the mesh itself
    /// is compared as [`Shape::mesh`]).
    fn eq(&self, other: &Body) -> bool {
        match (self, other) {
            (Body::Solid(a, na), Body::Solid(b, nb)) => a == b && na == nb,
            (Body::Mesh { extents: a, .. }, Body::Mesh { extents: b, .. }) => a == b,
            _ => false,
        }
    }
}

impl Shape {
    /// Signed distance (canonical units, negative inside) from `p` (canonical frame) to the
    /// surface: exact outside, a close bound inside, 1-Lipschitz; for a user's mesh, the mesh's
    /// signed distance (NaN when the mesh is not closed: its inside is undefined).
    /// Allocation-free.
    pub fn sdf(&self, p: &Point3<f32>) -> f32 {
        match &self.body {
            Body::Solid(_, body) => body.sdf(p),
            Body::Mesh { sdf: Some(sdf), .. } => sdf.distance(p),
            Body::Mesh { sdf: None, .. } => f32::NAN,
        }
    }

    /// Side lengths of the tight box (canonical units; the diagonal is 1).
    pub fn extents(&self) -> Vector3<f32> {
        match &self.body {
            Body::Solid(_, body) => body.extents(),
            Body::Mesh { extents, .. } => *extents,
        }
    }

    /// The parameters this instance was built from (serde-serialisable); `None` for a user's
    /// mesh.
    pub fn params(&self) -> Option<&ShapeParams> {
        match &self.body {
            Body::Solid(params, _) => Some(params),
            Body::Mesh { .. } => None,
        }
    }

    /// Up to `count` area-uniform random points on the outer surface (canonical frame): faces of
    /// a part buried inside another part are excluded, so every point has `|sdf| ≲ 5·10⁻⁴`.
    /// Fewer points come back only when almost all of the mesh is buried (never for our shapes).
    /// A user's mesh is sampled over all its faces.
    pub fn sample_surface(&self, rng: &mut Rng, count: usize) -> Vec<Point3<f32>> {
        match &self.body {
            Body::Solid(_, body) => body.sample_surface(&self.mesh, rng, count),
            Body::Mesh { .. } => primitives::sample_area(&self.mesh, rng, count, |_, _| true),
        }
    }

    /// The generated solid behind this shape (tests of the generator only).
    #[cfg(test)]
    pub(crate) fn solid_body(&self) -> &Normalised {
        match &self.body {
            Body::Solid(_, body) => body,
            Body::Mesh { .. } => panic!("{} is a user's mesh, not a generated solid", self.name),
        }
    }

    fn build(params: ShapeParams, name: String, size_m: Option<f32>) -> Shape {
        let (body, mesh) = Normalised::new(params.solid());
        Shape {
            category: params.category(),
            name,
            size_m: size_m.unwrap_or(body.raw_diagonal()),
            mesh,
            body: Body::Solid(Box::new(params), body),
        }
    }

    /// A user's instance of `category` from a mesh in metres whose up axis is `up`, otherwise in
    /// the category's canonical orientation (the front as the generator's instances have it, see
    /// the category's module): turned y up, centred on its tight box and scaled to diagonal 1
    /// ([`Mesh::normalize_to_canonical`]), with the diagonal as `size_m`. An open mesh renders
    /// and scores like a closed one; only [`Shape::sdf`] needs it closed.
    ///
    /// # Errors
    /// [`ShapeError::InvalidMesh`] for a mesh without triangles, with a corner that is not
    /// finite or a triangle naming a missing corner, or whose box is flat;
    /// [`ShapeError::MeshSize`] for a box diagonal outside [`USER_MESH_SIZE_M`].
    pub fn from_mesh(
        category: Category,
        name: String,
        mut mesh: Mesh,
        up: UpAxis,
    ) -> Result<Shape, ShapeError> {
        let invalid = |what: String| ShapeError::InvalidMesh {
            name: name.clone(),
            what,
        };
        if mesh.triangles.is_empty() {
            return Err(invalid("it has no triangles".into()));
        }
        let n = mesh.vertices.len();
        if let Some(t) = mesh
            .triangles
            .iter()
            .find(|t| t.iter().any(|&i| i as usize >= n))
        {
            return Err(invalid(format!(
                "triangle {t:?} names a vertex past its {n}"
            )));
        }
        let size_m = mesh
            .normalize_to_canonical(up)
            .map_err(|e| invalid(e.to_string()))?
            .original_diagonal;
        let (min, max) = USER_MESH_SIZE_M;
        if !(min..=max).contains(&size_m) {
            return Err(ShapeError::MeshSize { name, size_m });
        }
        let (lo, hi) = mesh.bounds().ok_or_else(|| invalid("no vertices".into()))?;
        let extents = hi - lo;
        if extents.min() <= 1e-4 {
            return Err(invalid(format!(
                "it is flat: its box is {:.4} x {:.4} x {:.4} m",
                extents.x * size_m,
                extents.y * size_m,
                extents.z * size_m
            )));
        }
        let sdf = MeshSdf::new(&mesh).ok().map(std::sync::Arc::new);
        Ok(Shape {
            category,
            name,
            size_m,
            mesh,
            body: Body::Mesh { extents, sdf },
        })
    }
}

/// The box diagonals (m) [`Shape::from_mesh`] takes for a tabletop object: a mesh outside
/// them is almost certainly in other units (millimetres) or not an object on a table.
pub const USER_MESH_SIZE_M: (f32, f32) = (0.02, 2.0);

/// A random instance of `category`, drawn from `rng`, at its natural physical size (within
/// [`size_range_m`]). Named `<category>_generated`. Use [`instance`] for split instances.
pub fn generate(category: Category, rng: &mut Rng) -> Shape {
    Shape::build(
        draw_params(category, rng),
        format!("{category}_generated"),
        None,
    )
}

/// Draw parameters that describe a valid solid within the category's size range. Rejection
/// sampling: the families' ranges are tuned so that nearly every draw is accepted; after 100
/// rejections (never seen) the last valid draw is kept.
pub(crate) fn draw_params(category: Category, rng: &mut Rng) -> ShapeParams {
    let (lo, hi) = size_range_m(category);
    let mut fallback = None;
    for _ in 0..100 {
        let params = ShapeParams::random(category, rng);
        let solid = params.solid();
        if params.check().is_err() || solid.validate().is_err() {
            continue;
        }
        let diag = solid.diagonal();
        if diag >= lo && diag <= hi {
            return params;
        }
        fallback = Some(params);
    }
    fallback.unwrap_or_else(|| canonical_params(category))
}

/// The instance described by `params`, named `name`, with physical size `size_m` (m).
///
/// # Errors
/// [`ShapeError::InvalidParams`] when a field is out of range or the fields describe no valid
/// solid (the message names the field or the part); [`ShapeError::InvalidSize`] for a size that is
/// not finite and positive.
pub fn from_params(params: &ShapeParams, name: String, size_m: f32) -> Result<Shape, ShapeError> {
    if !(size_m.is_finite() && size_m > 0.0) {
        return Err(ShapeError::InvalidSize(size_m));
    }
    let invalid = |what: String| ShapeError::InvalidParams {
        category: params.category(),
        what,
    };
    params.check().map_err(invalid)?;
    params.solid().validate().map_err(invalid)?;
    Ok(Shape::build(params.clone(), name, Some(size_m)))
}

fn canonical_params(category: Category) -> ShapeParams {
    match category {
        Category::Bottle => ShapeParams::Bottle(bottle::canonical()),
        Category::Bowl => ShapeParams::Bowl(bowl::canonical()),
        Category::Camera => ShapeParams::Camera(camera::canonical()),
        Category::Can => ShapeParams::Can(can::canonical()),
        Category::Laptop => ShapeParams::Laptop(laptop::canonical()),
        Category::Mug => ShapeParams::Mug(mug::canonical()),
    }
}

/// One fixed, typical instance per category (fixed parameters, in no split), named
/// `<category>_canonical`: a 0.5 l water bottle, a cereal bowl, a mirrorless camera, a 330 ml
/// soda can, a 14" laptop open at 105°, a straight mug with a D handle.
pub fn canonical(category: Category) -> Shape {
    Shape::build(
        canonical_params(category),
        format!("{category}_canonical"),
        None,
    )
}

/// Check that `mesh` is closed and consistently oriented: every directed edge `(a, b)` appears in
/// exactly one triangle and its opposite `(b, a)` in exactly one other, and no triangle repeats a
/// vertex. Holds for each closed part of a union, since parts share no vertices.
///
/// # Errors
/// [`MeshError::NotClosed`] naming the first offending edge or triangle.
pub fn check_closed_oriented(mesh: &Mesh) -> Result<(), MeshError> {
    let n = mesh.vertices.len() as u32;
    let mut edges: HashMap<(u32, u32), u32> = HashMap::with_capacity(mesh.triangles.len() * 3);
    for (i, t) in mesh.triangles.iter().enumerate() {
        if t.iter().any(|&v| v >= n) {
            return Err(MeshError::NotClosed(format!(
                "triangle {i} {t:?} indexes past the {n} vertices"
            )));
        }
        if t[0] == t[1] || t[1] == t[2] || t[0] == t[2] {
            return Err(MeshError::NotClosed(format!(
                "triangle {i} {t:?} repeats a vertex"
            )));
        }
        for k in 0..3 {
            let e = (t[k], t[(k + 1) % 3]);
            let c = edges.entry(e).or_insert(0);
            *c += 1;
            if *c > 1 {
                return Err(MeshError::NotClosed(format!(
                    "directed edge {e:?} is used by more than one triangle (triangle {i})"
                )));
            }
        }
    }
    for &(a, b) in edges.keys() {
        if !edges.contains_key(&(b, a)) {
            return Err(MeshError::NotClosed(format!(
                "edge ({a}, {b}) has no opposite edge: a hole or a flipped triangle"
            )));
        }
    }
    Ok(())
}

/// Signed volume enclosed by a closed mesh (positive for outward orientation), by the divergence
/// theorem; in the mesh's units cubed.
pub fn signed_volume(mesh: &Mesh) -> f64 {
    mesh.triangles
        .iter()
        .map(|t| {
            let [a, b, c] = t.map(|i| mesh.vertices[i as usize].coords.cast::<f64>());
            a.dot(&b.cross(&c)) / 6.0
        })
        .sum()
}

/// Shared field checks for the parameter structs.
pub(crate) mod checks {
    /// Every field is finite and strictly positive.
    pub(crate) fn positive(fields: &[(&str, f32)]) -> Result<(), String> {
        for &(name, v) in fields {
            if !(v.is_finite() && v > 0.0) {
                return Err(format!("`{name}` must be finite and > 0, got {v}"));
            }
        }
        Ok(())
    }

    /// Every field is finite and ≥ 0.
    pub(crate) fn non_negative(fields: &[(&str, f32)]) -> Result<(), String> {
        for &(name, v) in fields {
            if !(v.is_finite() && v >= 0.0) {
                return Err(format!("`{name}` must be finite and ≥ 0, got {v}"));
            }
        }
        Ok(())
    }

    /// `small < large`, naming both fields.
    pub(crate) fn less(small: (&str, f32), large: (&str, f32)) -> Result<(), String> {
        if small.1 < large.1 {
            Ok(())
        } else {
            Err(format!(
                "`{}` ({}) must be smaller than `{}` ({})",
                small.0, small.1, large.0, large.1
            ))
        }
    }

    /// `lo ≤ value ≤ hi`.
    pub(crate) fn within(name: &str, value: f32, lo: f32, hi: f32) -> Result<(), String> {
        if value.is_finite() && value >= lo && value <= hi {
            Ok(())
        } else {
            Err(format!("`{name}` must be in [{lo}, {hi}], got {value}"))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::primitives::Primitive;
    use super::primitives::tests::surface_points;
    use super::*;

    const SEEDS: u64 = 12;

    fn shapes_of(category: Category) -> Vec<Shape> {
        let mut out = vec![canonical(category)];
        out.extend((0..SEEDS).map(|s| generate(category, &mut Rng::new(1000 + s))));
        out
    }

    fn triangle_normal(mesh: &Mesh, t: usize) -> Vector3<f32> {
        let [a, b, c] = mesh.triangles[t].map(|i| mesh.vertices[i as usize]);
        (b - a).cross(&(c - a)).normalize()
    }

    /// Closed, oriented, non-degenerate, positive volume, centred with unit diagonal, moderate size.
    fn check_mesh(s: &Shape) {
        let m = &s.mesh;
        check_closed_oriented(m).unwrap_or_else(|e| panic!("{}: {e}", s.name));
        for (i, t) in m.triangles.iter().enumerate() {
            let [a, b, c] = t.map(|i| m.vertices[i as usize]);
            let area = 0.5 * (b - a).cross(&(c - a)).norm();
            assert!(
                area > 1e-9,
                "{}: triangle {i} is degenerate (area {area:e})",
                s.name
            );
        }
        let vol = signed_volume(m);
        assert!(vol > 1e-3, "{}: signed volume {vol}", s.name);
        let (lo, hi) = m.bounds().unwrap();
        assert!(
            (lo.coords + hi.coords).norm() < 1e-5,
            "{}: box not centred {lo} {hi}",
            s.name
        );
        assert!(
            ((hi - lo).norm() - 1.0).abs() < 1e-4,
            "{}: diagonal {}",
            s.name,
            (hi - lo).norm()
        );
        assert!(((hi - lo) - s.extents()).norm() < 1e-5);
        let n = m.triangles.len();
        assert!((300..=14_000).contains(&n), "{}: {n} triangles", s.name);
    }

    /// Surface samples on non-buried faces have |sdf| < 2e-3, on buried ones sdf < 0; stepping
    /// 2e-3 along the face normal goes outside, against it inside (≥ 98 %: sharp rims and thin
    /// collars can be thinner than 4e-3).
    fn check_sdf_on_surface(s: &Shape) {
        let mut rng = Rng::new(77);
        let samples = surface_points(&s.mesh, &mut rng, 3000);
        let (mut outer, mut worst, mut steps_ok) = (0usize, 0.0f32, 0usize);
        for &(p, t) in &samples {
            let d = s.sdf(&p);
            if s.solid_body()
                .inside_other_part(&p, s.solid_body().part_of_triangle(t))
            {
                assert!(d < 0.0, "{}: buried point {p} has sdf {d}", s.name);
                continue;
            }
            outer += 1;
            worst = worst.max(d.abs());
            assert!(d.abs() < 2e-3, "{}: sdf {d} at surface point {p}", s.name);
            let n = triangle_normal(&s.mesh, t);
            let delta = 2e-3;
            if s.sdf(&(p + n * delta)) > 0.0 && s.sdf(&(p - n * delta)) < 0.0 {
                steps_ok += 1;
            }
        }
        assert!(
            outer > samples.len() / 2,
            "{}: only {outer} outer samples",
            s.name
        );
        assert!(worst < 1e-3, "{}: worst |sdf| {worst}", s.name);
        assert!(
            steps_ok as f32 >= 0.98 * outer as f32,
            "{}: {steps_ok} of {outer} samples have the right sign off the surface",
            s.name
        );
    }

    /// Far outside is outside; the field is 1-Lipschitz (what sphere tracing and the SDF losses
    /// rely on) and its gradient has unit norm away from the surface (finite differences; ≥ 95 %
    /// of points, since differences that straddle a medial-axis kink are off by up to ~10 %).
    fn check_sdf_field(s: &Shape) {
        let mut rng = Rng::new(3);
        for _ in 0..200 {
            let dir = Vector3::new(
                rng.normal(0.0, 1.0),
                rng.normal(0.0, 1.0),
                rng.normal(0.0, 1.0),
            )
            .normalize();
            let p = Point3::from(dir * rng.range(0.9, 2.0));
            let d = s.sdf(&p);
            assert!(
                d >= p.coords.norm() - 0.5 - 1e-3,
                "{}: sdf {d} far outside at {p}",
                s.name
            );
        }
        let random_point = |rng: &mut Rng| {
            Point3::new(
                rng.range(-0.6, 0.6),
                rng.range(-0.6, 0.6),
                rng.range(-0.6, 0.6),
            )
        };
        for _ in 0..2000 {
            let p = random_point(&mut rng);
            let step = Vector3::new(
                rng.normal(0.0, 1.0),
                rng.normal(0.0, 1.0),
                rng.normal(0.0, 1.0),
            )
            .normalize()
                * rng.range(1e-3, 0.1);
            let q = p + step;
            let change = (s.sdf(&p) - s.sdf(&q)).abs();
            assert!(
                change <= step.norm() * 1.001 + 1e-6,
                "{}: sdf changes by {change} over {}",
                s.name,
                step.norm()
            );
        }
        let (mut tested, mut unit) = (0, 0);
        let h = 1e-3;
        while tested < 400 {
            let p = random_point(&mut rng);
            if s.sdf(&p).abs() < 0.01 {
                continue;
            }
            tested += 1;
            let g = Vector3::new(
                s.sdf(&(p + Vector3::x() * h)) - s.sdf(&(p - Vector3::x() * h)),
                s.sdf(&(p + Vector3::y() * h)) - s.sdf(&(p - Vector3::y() * h)),
                s.sdf(&(p + Vector3::z() * h)) - s.sdf(&(p - Vector3::z() * h)),
            ) / (2.0 * h);
            if (g.norm() - 1.0).abs() < 0.02 {
                unit += 1;
            }
        }
        assert!(
            unit >= 380,
            "{}: only {unit} of 400 gradients have unit norm",
            s.name
        );
    }

    /// Revolution solids: the mesh is invariant under rotation by one segment about y (each
    /// vertex has a partner), and the SDF under any rotation about y.
    fn check_y_symmetry(s: &Shape) {
        let Primitive::Revolution(_) = &s.body_parts()[0] else {
            panic!("{}: not a solid of revolution", s.name);
        };
        let m = &s.mesh;
        let key = |p: &Point3<f32>| {
            (
                (p.x * 1e4).round() as i64,
                (p.y * 1e4).round() as i64,
                (p.z * 1e4).round() as i64,
            )
        };
        let set: std::collections::HashSet<_> = m.vertices.iter().map(key).collect();
        // Ring size: vertices at the height of the first off-axis vertex with its radius.
        let v0 = m.vertices.iter().find(|v| v.x.hypot(v.z) > 0.05).unwrap();
        let ring = m
            .vertices
            .iter()
            .filter(|v| {
                (v.y - v0.y).abs() < 1e-7 && (v.x.hypot(v.z) - v0.x.hypot(v0.z)).abs() < 1e-6
            })
            .count();
        assert!(ring >= 12, "{}: ring of {ring}", s.name);
        let step = std::f32::consts::TAU / ring as f32;
        let (sn, cs) = step.sin_cos();
        let mut missing = 0;
        for v in &m.vertices {
            let r = Point3::new(cs * v.x - sn * v.z, v.y, sn * v.x + cs * v.z);
            let k = key(&r);
            let near =
                (-1..=1).any(|dx| (-1..=1).any(|dz| set.contains(&(k.0 + dx, k.1, k.2 + dz))));
            if !near {
                missing += 1;
            }
        }
        assert_eq!(
            missing, 0,
            "{}: {missing} vertices lack a rotated partner",
            s.name
        );
        let mut rng = Rng::new(9);
        for _ in 0..200 {
            let p = Point3::new(
                rng.range(-0.6, 0.6),
                rng.range(-0.6, 0.6),
                rng.range(-0.6, 0.6),
            );
            let (sn, cs) = rng.range(0.0, std::f32::consts::TAU).sin_cos();
            let q = Point3::new(cs * p.x - sn * p.z, p.y, sn * p.x + cs * p.z);
            assert!(
                (s.sdf(&p) - s.sdf(&q)).abs() < 1e-5,
                "{}: sdf not symmetric at {p}",
                s.name
            );
        }
    }

    impl Shape {
        fn body_parts(&self) -> Vec<Primitive> {
            self.solid_body()
                .parts()
                .iter()
                .map(|p| p.primitive.clone())
                .collect()
        }
    }

    fn check_category(category: Category) {
        for s in shapes_of(category) {
            assert_eq!(s.category, category);
            s.solid_body()
                .validate()
                .unwrap_or_else(|e| panic!("{}: {e}", s.name));
            check_mesh(&s);
            check_sdf_on_surface(&s);
            check_sdf_field(&s);
            if category.is_y_symmetric() {
                check_y_symmetry(&s);
            }
            let (lo, hi) = size_range_m(category);
            assert!(
                s.size_m >= 0.99 * lo && s.size_m <= 1.01 * hi,
                "{}: size {}",
                s.name,
                s.size_m
            );
        }
    }

    #[test]
    fn bottles_are_valid() {
        check_category(Category::Bottle);
    }

    #[test]
    fn bowls_are_valid() {
        check_category(Category::Bowl);
    }

    #[test]
    fn cameras_are_valid() {
        check_category(Category::Camera);
    }

    #[test]
    fn cans_are_valid() {
        check_category(Category::Can);
    }

    #[test]
    fn laptops_are_valid() {
        check_category(Category::Laptop);
    }

    #[test]
    fn mugs_are_valid() {
        check_category(Category::Mug);
    }

    #[test]
    fn distractors_are_valid() {
        let mut rng = Rng::new(4);
        let mut kinds = std::collections::HashSet::new();
        for _ in 0..30 {
            let d = distractor(&mut rng);
            kinds.insert(d.kind);
            check_closed_oriented(&d.mesh).unwrap_or_else(|e| panic!("{}: {e}", d.name));
            assert!(signed_volume(&d.mesh) > 0.0);
            let (lo, hi) = d.mesh.bounds().unwrap();
            assert!(((hi - lo).norm() - 1.0).abs() < 1e-4 && (lo.coords + hi.coords).norm() < 1e-5);
            assert!(
                d.size_m > 0.04 && d.size_m < 0.45,
                "{}: {}",
                d.name,
                d.size_m
            );
            let pts = d.sample_surface(&mut rng, 300);
            assert_eq!(pts.len(), 300);
            for p in pts {
                assert!(
                    d.sdf(&p).abs() < 2e-3,
                    "{}: sdf {} at {p}",
                    d.name,
                    d.sdf(&p)
                );
            }
        }
        assert_eq!(kinds.len(), DistractorKind::ALL.len());
    }

    #[test]
    fn category_orientations() {
        for seed in 0..6 {
            // Mug: the handle (second part) lies on +x of the cup's axis, in the x–y plane.
            let s = generate(Category::Mug, &mut Rng::new(seed));
            let (cup, handle) = s.part_vertices();
            let axis_x = cup.iter().map(|v| v.x).sum::<f32>() / cup.len() as f32;
            let hx = handle.iter().map(|v| v.x).fold(f32::NEG_INFINITY, f32::max);
            let cx = cup.iter().map(|v| v.x).fold(f32::NEG_INFINITY, f32::max);
            assert!(
                hx > cx + 0.05 && hx > axis_x,
                "{}: handle at x {hx}, cup to {cx}",
                s.name
            );
            let hz = handle.iter().map(|v| v.z).sum::<f32>() / handle.len() as f32;
            assert!(hz.abs() < 1e-4);
            // Camera: the lens (second part) reaches furthest along +z.
            let s = generate(Category::Camera, &mut Rng::new(seed));
            let (body, lens) = s.part_vertices();
            let zmax = |v: &[Point3<f32>]| v.iter().map(|p| p.z).fold(f32::NEG_INFINITY, f32::max);
            assert!(zmax(&lens) > zmax(&body) + 0.05, "{}", s.name);
            // ... and the grip (third part, when there is one) is on −x.
            if let ShapeParams::Camera(CameraParams { grip: Some(_), .. }) = s.params().unwrap() {
                let grip = s.part_vertex_set(2);
                assert!(grip.iter().all(|v| v.x < 0.0), "{}: grip not on −x", s.name);
            }
            // Laptop: base (first part) at the bottom, lid (second part) above it; its lowest
            // edge is at the back (−z).
            let s = generate(Category::Laptop, &mut Rng::new(seed));
            let (base, lid) = s.part_vertices();
            let ymax = |v: &[Point3<f32>]| v.iter().map(|p| p.y).fold(f32::NEG_INFINITY, f32::max);
            assert!(ymax(&lid) > ymax(&base) + 0.2, "{}", s.name);
            let low = lid.iter().min_by(|a, b| a.y.total_cmp(&b.y)).unwrap();
            assert!(low.z < 0.0, "{}: lid's lowest point at z {}", s.name, low.z);
        }
    }

    impl Shape {
        /// Vertices of part `index`.
        fn part_vertex_set(&self, index: usize) -> Vec<Point3<f32>> {
            let mut ids = std::collections::BTreeSet::new();
            for (t, tri) in self.mesh.triangles.iter().enumerate() {
                if self.solid_body().part_of_triangle(t) == index {
                    ids.extend(tri.iter().copied());
                }
            }
            ids.into_iter()
                .map(|i| self.mesh.vertices[i as usize])
                .collect()
        }

        /// Vertices of the first part and of the second part.
        fn part_vertices(&self) -> (Vec<Point3<f32>>, Vec<Point3<f32>>) {
            (self.part_vertex_set(0), self.part_vertex_set(1))
        }
    }

    #[test]
    fn mug_handle_ends_are_buried_in_the_wall() {
        for seed in 0..40 {
            let ShapeParams::Mug(p) = draw_params(Category::Mug, &mut Rng::new(seed)) else {
                unreachable!()
            };
            let path = p.handle_path();
            for end in [path[0], path[path.len() - 1]] {
                // The end cap's centre is in the wall: between the inner and outer radius.
                assert!(
                    end[0] > p.inner(end[1]) && end[0] < p.outer(end[1]),
                    "seed {seed}"
                );
            }
        }
    }

    #[test]
    fn generation_is_deterministic_and_varied() {
        for c in Category::ALL {
            let a = generate(c, &mut Rng::new(42));
            let b = generate(c, &mut Rng::new(42));
            assert_eq!(a, b, "{c}");
            let shapes: Vec<Shape> = (0..20).map(|i| instance(c, Split::Train, i)).collect();
            for i in 0..shapes.len() {
                for j in i + 1..shapes.len() {
                    assert_ne!(shapes[i].params(), shapes[j].params(), "{c}: {i} and {j}");
                }
            }
            // Proportions spread: the tight box's aspect ratios vary by more than 15 %.
            let ratios: Vec<f32> = shapes
                .iter()
                .map(|s| s.extents().y / s.extents().x)
                .collect();
            let (lo, hi) = ratios
                .iter()
                .fold((f32::INFINITY, 0.0f32), |(l, h), &r| (l.min(r), h.max(r)));
            assert!(hi > 1.15 * lo, "{c}: height/width ratios {lo}..{hi}");
            let sizes: Vec<f32> = shapes.iter().map(|s| s.size_m).collect();
            let (slo, shi) = sizes
                .iter()
                .fold((f32::INFINITY, 0.0f32), |(l, h), &r| (l.min(r), h.max(r)));
            assert!(shi > 1.15 * slo, "{c}: sizes {slo}..{shi}");
        }
    }

    #[test]
    fn sizes_stay_in_their_ranges() {
        for c in Category::ALL {
            let (lo, hi) = size_range_m(c);
            for i in 0..60 {
                let s = instance(c, Split::Val, i);
                assert!(
                    s.size_m >= 0.995 * lo && s.size_m <= 1.005 * hi,
                    "{}: {}",
                    s.name,
                    s.size_m
                );
            }
        }
    }

    #[test]
    fn params_round_trip_through_json() {
        for c in Category::ALL {
            let s = instance(c, Split::Test, 1);
            let json = serde_json::to_string(s.params().unwrap()).unwrap();
            let back: ShapeParams = serde_json::from_str(&json).unwrap();
            let t = from_params(&back, s.name.clone(), s.size_m).unwrap();
            assert_eq!(t.mesh, s.mesh, "{c}");
            assert_eq!(t.params(), s.params());
        }
    }

    #[test]
    fn bad_params_are_rejected_with_the_field_name() {
        let ShapeParams::Bottle(mut p) = canonical(Category::Bottle).params().unwrap().clone()
        else {
            unreachable!()
        };
        p.neck_radius_m = 0.05;
        let err = from_params(&ShapeParams::Bottle(p), "x".into(), 0.2).unwrap_err();
        assert!(err.to_string().contains("neck_radius_m"), "{err}");
        let ShapeParams::Mug(mut p) = canonical(Category::Mug).params().unwrap().clone() else {
            unreachable!()
        };
        p.wall_m = f32::NAN;
        let err = from_params(&ShapeParams::Mug(p), "x".into(), 0.2).unwrap_err();
        assert!(err.to_string().contains("wall_m"), "{err}");
        let ok = canonical(Category::Can).params().unwrap().clone();
        assert_eq!(
            from_params(&ok, "x".into(), -1.0).unwrap_err(),
            ShapeError::InvalidSize(-1.0)
        );
        assert!(from_params(&ok, "x".into(), 0.15).is_ok());
    }

    #[test]
    fn canonical_shapes_are_named_and_fixed() {
        for c in Category::ALL {
            let s = canonical(c);
            assert_eq!(s.name, format!("{c}_canonical"));
            assert_eq!(s, canonical(c));
            let (lo, hi) = size_range_m(c);
            assert!(s.size_m >= lo && s.size_m <= hi, "{c}: {}", s.size_m);
        }
    }

    #[test]
    fn surface_samples_avoid_buried_faces() {
        let s = canonical(Category::Camera);
        let pts = s.sample_surface(&mut Rng::new(1), 2000);
        assert_eq!(pts.len(), 2000);
        let worst = pts.iter().map(|p| s.sdf(p).abs()).fold(0.0, f32::max);
        assert!(worst < 1e-3, "worst |sdf| {worst}");
    }

    /// Orthographic, flat-shaded picture of a mesh (canonical frame) seen from `yaw`/`pitch`.
    fn draw(mesh: &Mesh, yaw: f32, pitch: f32, size: usize, tile: &mut [f32]) {
        let r = nalgebra::Rotation3::from_euler_angles(pitch, 0.0, 0.0)
            * nalgebra::Rotation3::from_euler_angles(0.0, yaw, 0.0);
        let v: Vec<Point3<f32>> = mesh.vertices.iter().map(|p| r * p).collect();
        let mut depth = vec![f32::NEG_INFINITY; size * size];
        let light = Vector3::new(0.4, 0.6, 0.7).normalize();
        let to_px = |p: &Point3<f32>| {
            (
                (p.x + 0.55) / 1.1 * size as f32,
                (0.55 - p.y) / 1.1 * size as f32,
            )
        };
        for t in &mesh.triangles {
            let [a, b, c] = t.map(|i| v[i as usize]);
            let n = (b - a).cross(&(c - a));
            if n.z <= 0.0 {
                continue;
            }
            let shade = 0.25 + 0.75 * n.normalize().dot(&light).max(0.0);
            let (pa, pb, pc) = (to_px(&a), to_px(&b), to_px(&c));
            let x0 = pa.0.min(pb.0).min(pc.0).floor().max(0.0) as usize;
            let x1 = (pa.0.max(pb.0).max(pc.0).ceil() as usize).min(size - 1);
            let y0 = pa.1.min(pb.1).min(pc.1).floor().max(0.0) as usize;
            let y1 = (pa.1.max(pb.1).max(pc.1).ceil() as usize).min(size - 1);
            let area = (pb.0 - pa.0) * (pc.1 - pa.1) - (pb.1 - pa.1) * (pc.0 - pa.0);
            if area.abs() < 1e-12 {
                continue;
            }
            for y in y0..=y1 {
                for x in x0..=x1 {
                    let (px, py) = (x as f32 + 0.5, y as f32 + 0.5);
                    let w0 = ((pb.0 - px) * (pc.1 - py) - (pb.1 - py) * (pc.0 - px)) / area;
                    let w1 = ((pc.0 - px) * (pa.1 - py) - (pc.1 - py) * (pa.0 - px)) / area;
                    let w2 = 1.0 - w0 - w1;
                    if w0 < 0.0 || w1 < 0.0 || w2 < 0.0 {
                        continue;
                    }
                    let z = w0 * a.z + w1 * b.z + w2 * c.z;
                    if z > depth[y * size + x] {
                        depth[y * size + x] = z;
                        tile[y * size + x] = shade;
                    }
                }
            }
        }
    }

    /// Preview pictures of the canonical and 7 training instances per category (and 8 distractors),
    /// three views each, written
    /// to the temp directory: `cargo test --lib world::shapes::tests::preview -- --ignored`.
    #[test]
    #[ignore]
    fn preview() {
        let size = 160;
        let views = [(0.6f32, 0.35f32), (2.2, 0.2), (-0.9, -0.5)];
        let rows: Vec<(String, Vec<Mesh>)> = Category::ALL
            .iter()
            .map(|&c| {
                (
                    c.name().to_string(),
                    std::iter::once(canonical(c).mesh)
                        .chain((0..7).map(|i| instance(c, Split::Train, i).mesh))
                        .collect(),
                )
            })
            .chain(std::iter::once((
                "distractor".to_string(),
                (0..8).map(|i| distractor(&mut Rng::new(i)).mesh).collect(),
            )))
            .collect();
        for (name, meshes) in rows {
            let (w, h) = (size * meshes.len(), size * views.len());
            let mut img = image::GrayImage::new(w as u32, h as u32);
            for (i, m) in meshes.iter().enumerate() {
                for (j, &(yaw, pitch)) in views.iter().enumerate() {
                    let mut tile = vec![0.0f32; size * size];
                    draw(m, yaw, pitch, size, &mut tile);
                    for y in 0..size {
                        for x in 0..size {
                            let v = (tile[y * size + x] * 255.0) as u8;
                            img.put_pixel(
                                (i * size + x) as u32,
                                (j * size + y) as u32,
                                image::Luma([v]),
                            );
                        }
                    }
                }
            }
            let path = std::env::temp_dir().join(format!("icaps_shapes_{name}.png"));
            img.save(&path).unwrap();
            println!("{}", path.display());
        }
    }

    /// Timing note (run with `--ignored --nocapture`, release or test profile).
    #[test]
    #[ignore]
    fn timing() {
        for c in Category::ALL {
            let t0 = std::time::Instant::now();
            let n = 20;
            let shapes: Vec<Shape> = (0..n).map(|i| instance(c, Split::Train, i)).collect();
            let gen_ms = t0.elapsed().as_secs_f64() * 1e3 / n as f64;
            let mut rng = Rng::new(0);
            let pts: Vec<Point3<f32>> = (0..100_000)
                .map(|_| {
                    Point3::new(
                        rng.range(-0.6, 0.6),
                        rng.range(-0.6, 0.6),
                        rng.range(-0.6, 0.6),
                    )
                })
                .collect();
            // Thread CPU time (clock ticks of 10 ms), which the other jobs on a shared machine do
            // not inflate the way they inflate wall time.
            let cpu_s = || {
                let stat = std::fs::read_to_string("/proc/thread-self/stat").unwrap_or_default();
                let after = stat.rsplit(')').next().unwrap_or("");
                let f: Vec<f64> = after
                    .split_whitespace()
                    .map(|x| x.parse().unwrap_or(0.0))
                    .collect();
                (f.get(11).copied().unwrap_or(0.0) + f.get(12).copied().unwrap_or(0.0)) / 100.0
            };
            let t1 = std::time::Instant::now();
            let c1 = cpu_s();
            let mut acc = 0.0;
            for s in &shapes {
                for p in &pts {
                    acc += s.sdf(p);
                }
            }
            let calls = (n * pts.len()) as f64;
            let sdf_us = t1.elapsed().as_secs_f64() * 1e6 / calls;
            let sdf_cpu_us = (cpu_s() - c1) * 1e6 / calls;
            let tris = shapes.iter().map(|s| s.mesh.triangles.len()).sum::<usize>() / n;
            let max_tris = shapes
                .iter()
                .map(|s| s.mesh.triangles.len())
                .max()
                .unwrap_or(0);
            println!(
                "{c}: generate {gen_ms:.2} ms, sdf {sdf_us:.3} µs wall, {sdf_cpu_us:.3} µs cpu, {tris} triangles, max {max_tris} ({acc:.1})"
            );
        }
    }
}
