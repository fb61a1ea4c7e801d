//! Levels of detail for rendering a mesh into small crops: the full mesh plus simplified
//! copies at halving triangle counts, each with its measured geometric error, and the choice
//! of the coarsest level whose error, projected into the crop, stays under
//! [`LOD_MAX_ERROR_PX`].
//!
//! A crop of a detailed mesh draws mostly sub-pixel triangles, and the rasteriser's cost is per
//! triangle (see `benches/README.md`, section `render`); a level whose surface is everywhere
//! within a quarter pixel of the full one moves a silhouette by at most that much and changes
//! a depth by the same distance along the surface normal. Build a [`LodMesh`] once per mesh
//! (the codebook's canonical instance, the training targets' canonical instance) and call
//! [`LodMesh::select`] per crop.

use crate::geometry::{Intrinsics, ObjectPose};
use crate::mesh::render::NEAR_PLANE_M;

use super::Mesh;
use super::simplify::simplify_levels;

/// The largest projected geometric error a chosen level may have, pixels. A quarter pixel: a
/// silhouette pixel centre can change side only where the full silhouette passes within a
/// quarter pixel of it, and a depth differs by at most the error over the cosine of the
/// surface's slope.
pub const LOD_MAX_ERROR_PX: f32 = 0.25;

/// Levels stop once a collapse's quadric error (a sum of squared plane distances, so a few
/// times the measured error) would exceed this fraction of the mesh's bounding radius: a
/// 64-pixel crop of the whole object has pixels of ~3 % of the radius, so coarser levels would
/// only serve crops of a handful of pixels.
const MAX_LEVEL_ERROR_OF_RADIUS: f32 = 0.05;

/// No level below this many triangles is built.
const MIN_LEVEL_TRIANGLES: usize = 64;

/// One level: a mesh and its measured error.
#[derive(Debug, Clone, PartialEq)]
pub struct LodLevel {
    /// The mesh of this level (level 0: the full mesh).
    pub mesh: Mesh,
    /// The largest distance between this level's surface and the full mesh's, in the mesh's
    /// units (0 for the full mesh); see [`super::Simplified::max_error`].
    pub max_error: f32,
}

/// A mesh with simplified levels for crops; see the module docs.
#[derive(Debug, Clone, PartialEq)]
pub struct LodMesh {
    /// Level 0 is the full mesh; then strictly fewer triangles and non-decreasing errors.
    levels: Vec<LodLevel>,
    /// The largest distance of a vertex from the mesh origin, in the mesh's units.
    radius: f32,
}

impl LodMesh {
    /// Build the levels of `mesh`: simplified copies at ½, ¼, … of its triangles (at least
    /// `MIN_LEVEL_TRIANGLES`), stopping at a quadric error of 5 % of its bounding radius, each with
    /// its measured error. A mesh that cannot be simplified (not closed, see
    /// [`super::simplify()`]) gets the full level only, so every mesh can be drawn through
    /// a `LodMesh`. Costs a few tens of milliseconds for 10k triangles: once per mesh.
    pub fn new(mesh: &Mesh) -> LodMesh {
        let radius = mesh
            .vertices
            .iter()
            .map(|p| p.coords.norm())
            .fold(0.0f32, f32::max);
        let mut levels = vec![LodLevel {
            mesh: mesh.clone(),
            max_error: 0.0,
        }];
        let mut targets = Vec::new();
        let mut n = mesh.triangles.len() / 2;
        while n >= MIN_LEVEL_TRIANGLES {
            targets.push(n);
            n /= 2;
        }
        if let Ok(simplified) = simplify_levels(mesh, &targets, MAX_LEVEL_ERROR_OF_RADIUS * radius)
        {
            // Errors are measured, so a later level could in principle measure lower than an
            // earlier one; keep them non-decreasing so that the choice can stop at the first
            // level that is too coarse.
            let mut worst = 0.0f32;
            for level in simplified {
                worst = worst.max(level.max_error);
                levels.push(LodLevel {
                    mesh: level.mesh,
                    max_error: worst,
                });
            }
        }
        LodMesh { levels, radius }
    }

    /// The levels, full mesh first.
    pub fn levels(&self) -> &[LodLevel] {
        &self.levels
    }

    /// The full mesh.
    pub fn full(&self) -> &Mesh {
        &self.levels[0].mesh
    }

    /// The index of the level to draw with intrinsics `k` at `pose` (see [`LodMesh::select`]).
    ///
    /// The error `e` (mesh units) becomes `e·size_m` metres; at depth `z` a displacement of
    /// `δ` metres moves its image by at most `f·δ·√(1 + tan²θ)/z` pixels, `θ` the ray's angle
    /// off the optical axis. Both are bounded over the object's bounding sphere: the nearest
    /// depth `z_near = t_z − size_m·radius` and `tan θ ≤ (|t_x|, |t_y|) + size_m·radius` over
    /// `z_near`. A sphere reaching the near plane gets the full mesh. Allocation-free.
    pub fn level_for(&self, k: &Intrinsics, pose: &ObjectPose) -> usize {
        let t = pose.translation_m;
        let reach = pose.size_m * self.radius;
        let z_near = t.z - reach;
        // NaN poses fail `is_finite` and so take the full mesh too.
        if !z_near.is_finite() || z_near <= NEAR_PLANE_M {
            return 0;
        }
        let tan_x = (t.x.abs() + reach) / z_near;
        let tan_y = (t.y.abs() + reach) / z_near;
        let px_per_unit =
            k.fx.max(k.fy) * pose.size_m * (1.0 + tan_x * tan_x + tan_y * tan_y).sqrt() / z_near;
        let budget = LOD_MAX_ERROR_PX / px_per_unit;
        if !budget.is_finite() {
            return 0;
        }
        // Errors are non-decreasing with the level: the last level within budget.
        self.levels
            .iter()
            .rposition(|l| l.max_error <= budget)
            .unwrap_or(0)
    }

    /// The coarsest level whose error projects to at most [`LOD_MAX_ERROR_PX`] pixels for a
    /// draw with intrinsics `k` at `pose` (camera_from_object, as [`crate::mesh::render::
    /// Rasterizer::draw`] takes it); the full mesh when nothing coarser qualifies.
    /// Allocation-free; called once per crop.
    pub fn select(&self, k: &Intrinsics, pose: &ObjectPose) -> &Mesh {
        &self.levels[self.level_for(k, pose)].mesh
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::test_shapes::{cuboid, torus};
    use nalgebra::{UnitQuaternion, Vector3};

    fn crop_k(f: f32) -> Intrinsics {
        Intrinsics {
            fx: f,
            fy: f,
            cx: 31.5,
            cy: 31.5,
            width: 64,
            height: 64,
        }
    }

    #[test]
    fn levels_halve_and_the_choice_follows_the_projected_error() {
        let mesh = torus(0.35, 0.12, 100, 50);
        let lod = LodMesh::new(&mesh);
        let levels = lod.levels();
        assert!(levels.len() >= 4, "{} levels", levels.len());
        assert_eq!(levels[0].mesh, mesh);
        for pair in levels.windows(2) {
            assert!(pair[1].mesh.triangles.len() < pair[0].mesh.triangles.len());
            assert!(pair[1].max_error >= pair[0].max_error);
            pair[1].mesh.check_closed().unwrap();
        }
        // A 64-pixel crop spanning the torus's bounding sphere (radius 0.47 units) at 1 m.
        let pose = ObjectPose::new(
            UnitQuaternion::identity(),
            Vector3::new(0.0, 0.0, 1.0),
            0.25,
        );
        let k = crop_k(64.0 / (2.0 * 0.47 * 0.25));
        let chosen = lod.level_for(&k, &pose);
        assert!(
            chosen > 0,
            "a crop this coarse must take a simplified level"
        );
        let z_near: f32 = 1.0 - 0.25 * 0.47;
        let tan = 0.25 * 0.47 / z_near;
        let px = |e: f32| e * k.fx * 0.25 * (1.0 + 2.0 * tan * tan).sqrt() / z_near;
        assert!(px(levels[chosen].max_error) <= LOD_MAX_ERROR_PX);
        if let Some(next) = levels.get(chosen + 1) {
            assert!(px(next.max_error) > LOD_MAX_ERROR_PX);
        }
        // Ten times the focal length: the error budget shrinks, a finer level (or the full).
        let fine = crop_k(k.fx * 10.0);
        assert!(lod.level_for(&fine, &pose) < chosen);
        // An object reaching the near plane is drawn in full.
        let near = ObjectPose::new(
            UnitQuaternion::identity(),
            Vector3::new(0.0, 0.0, 0.1),
            0.25,
        );
        assert_eq!(lod.level_for(&k, &near), 0);
        assert_eq!(lod.select(&k, &near), &mesh);
    }

    #[test]
    fn an_open_mesh_keeps_only_its_full_level() {
        let mut open = cuboid(1.0, 1.0, 1.0);
        open.triangles.pop();
        let lod = LodMesh::new(&open);
        assert_eq!(lod.levels().len(), 1);
        assert_eq!(lod.full(), &open);
        let pose = ObjectPose::new(UnitQuaternion::identity(), Vector3::new(0.0, 0.0, 5.0), 1.0);
        assert_eq!(lod.select(&crop_k(10.0), &pose), &open);
    }
}
