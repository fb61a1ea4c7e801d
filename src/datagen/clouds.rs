//! LatentNet inputs: partial point clouds of a training instance as the tracker would see them.
//!
//! The instance is rendered alone on a table from a random upper-hemisphere view with sensor
//! noise; the masked pixels (eroded by one pixel, as the tracker erodes detection masks) are
//! back-projected and mapped into the object frame through a *perturbed* pose (rotation error
//! of ~5°, paper §III-C, size error of ~5 %, translation error of ~1 cm), normalised by the
//! perturbed size, and farthest-point sampled.

use super::ae::random_view;
use super::instances::TrainingShape;
use crate::geometry::rotation::egocentric_from_allocentric;
use crate::geometry::{Intrinsics, ObjectPose};
use crate::mesh::render::{DepthBuffer, Rasterizer};
use crate::rng::Rng;
use crate::shape::points::farthest_point_sampling;
use crate::world::noise::{NoiseModel, NoiseScratch};
use nalgebra::{Point3, UnitQuaternion, Vector3};

/// Makes clouds; owns its buffers.
pub struct CloudMaker {
    k: Intrinsics,
    raster: Rasterizer,
    buf: DepthBuffer,
    noise: NoiseModel,
    scratch: NoiseScratch,
    points: Vec<Point3<f32>>,
    dist2: Vec<f32>,
    picked: Vec<usize>,
}

impl Default for CloudMaker {
    fn default() -> Self {
        let k = Intrinsics::NOCS_REAL;
        CloudMaker {
            k,
            raster: Rasterizer::new(),
            buf: DepthBuffer::new(k.width, k.height),
            noise: NoiseModel::structured_light(),
            scratch: NoiseScratch::new(k.width, k.height),
            points: Vec::new(),
            dist2: Vec::new(),
            picked: Vec::new(),
        }
    }
}

impl CloudMaker {
    /// One cloud of `n` points of `shape` (canonical units of the perturbed pose), or `None`
    /// if the view shows fewer than 32 object pixels.
    ///
    /// # Errors
    /// The noise model rejects the frame (a size mismatch: a bug).
    pub fn make(
        &mut self,
        shape: &TrainingShape,
        n: usize,
        rng: &mut Rng,
    ) -> crate::Result<Option<Vec<Point3<f32>>>> {
        let s = shape.size_m;
        let allo = random_view(rng);
        let z = rng.range(0.45, 1.2).max(1.6 * s);
        let (u, v) = (rng.range(200.0, 440.0), rng.range(150.0, 330.0));
        let t = self.k.backproject(u, v, z).coords;
        let pose = ObjectPose::new(egocentric_from_allocentric(&allo, &t), t, s);
        self.buf.clear();
        self.raster
            .draw(&mut self.buf, &self.k, &shape.mesh, &pose, 1);
        self.noise
            .apply(&mut self.buf.depth_m, &self.k, rng, &mut self.scratch)?;
        let (w, h) = (self.k.width as usize, self.k.height as usize);
        self.points.clear();
        for y in 1..h - 1 {
            for x in 1..w - 1 {
                let i = y * w + x;
                let inside = |j: usize| self.buf.instance[j] == 1;
                // 4-connected erosion by one pixel.
                if !(inside(i) && inside(i - 1) && inside(i + 1) && inside(i - w) && inside(i + w))
                {
                    continue;
                }
                let d = self.buf.depth_m[i];
                if d > 0.0 {
                    self.points.push(self.k.backproject(x as f32, y as f32, d));
                }
            }
        }
        if self.points.len() < 32 {
            return Ok(None);
        }
        // The estimate the tracker would hold: ~5° rotation error, 5 % size, 1 cm translation.
        let axis = Vector3::new(
            rng.normal(0.0, 1.0),
            rng.normal(0.0, 1.0),
            rng.normal(0.0, 1.0),
        );
        let angle = rng.normal(0.0, 5f32.to_radians());
        let dr = UnitQuaternion::from_scaled_axis(axis.normalize() * angle);
        let estimate = ObjectPose::new(
            dr * pose.rotation,
            pose.translation_m
                + Vector3::new(
                    rng.normal(0.0, 0.01),
                    rng.normal(0.0, 0.01),
                    rng.normal(0.0, 0.01),
                ),
            s * (1.0 + rng.normal(0.0, 0.05)).clamp(0.8, 1.2),
        );
        self.dist2.resize(self.points.len(), 0.0);
        self.picked.resize(n, 0);
        farthest_point_sampling(&self.points, &mut self.dist2, &mut self.picked);
        Ok(Some(
            self.picked
                .iter()
                .map(|&i| estimate.inverse_transform_point(&self.points[i]))
                .collect(),
        ))
    }
}
