//! Auto-encoder training pairs (paper §III-B): a noisy, cluttered, jittered crop of a training
//! instance, and the clean crop of the canonical instance at the same allocentric rotation.

use super::DatagenSpec;
use super::instances::TrainingShape;
use crate::filter::crop::{DepthView, crop_normalised, normalise_rendered};
use crate::geometry::roi::Roi;
use crate::geometry::rotation::egocentric_from_allocentric;
use crate::geometry::{Intrinsics, ObjectPose};
use crate::mesh::render::{DepthBuffer, Rasterizer};
use crate::mesh::{LodMesh, Mesh};
use crate::rng::Rng;
use crate::world::noise::{NoiseModel, NoiseScratch};
use crate::world::scene::box_mesh;
use crate::world::scene::depth_to_mm;
use nalgebra::{UnitQuaternion, Vector3};

/// One pair, written into caller-owned rows of length `crop_px²`.
pub struct PairRows<'a> {
    pub input: &'a mut [u8],
    pub target: &'a mut [u8],
    pub mask: &'a mut [u8],
    /// The pair's allocentric rotation `[w, x, y, z]` (what a codebook lookup should find).
    pub rotation: &'a mut [f32],
}

/// Makes pairs; owns every buffer it needs (allocation-free per pair once warm).
pub struct PairMaker<'a> {
    spec: &'a DatagenSpec,
    /// The canonical instance with its levels of detail: each target crop draws the coarsest
    /// level within a quarter pixel of the full mesh ([`LodMesh::select`]).
    canonical: &'a LodMesh,
    table: Mesh,
    k: Intrinsics,
    raster: Rasterizer,
    /// Renders the canonical crops: with back-face culling when `canonical` is closed (seen
    /// from outside at `z0`, culling skips half the triangles and changes no pixel beyond
    /// rounding at the silhouette).
    canonical_raster: Rasterizer,
    window: DepthBuffer,
    crop: DepthBuffer,
    window_mm: Vec<u16>,
    normalised: Vec<f32>,
    noise: [NoiseModel; 2],
    scratch: Option<(u32, u32, NoiseScratch)>,
    /// σ of the RoI jitter in centre (fraction of the crop side) and depth (fraction of the
    /// size); 0 crops at the true RoI.
    pub roi_jitter: f32,
    /// The hypothesised size is the true one times U(lo, hi).
    pub size_jitter: (f32, f32),
}

/// A random allocentric rotation of an upright object seen from the upper hemisphere: the
/// camera at elevation U(0°, 85°), any azimuth, rolled by N(0, 12°) about its optical axis.
/// Returned as `camera_from_object` for an object on the optical axis.
pub fn random_view(rng: &mut Rng) -> UnitQuaternion<f32> {
    let elevation = rng.range(0.0, 85.0).to_radians();
    let azimuth = rng.range(0.0, std::f32::consts::TAU);
    let roll = rng.normal(0.0, 12f32.to_radians());
    // Object y up; camera looking along +z at the object from elevation e above the x–z plane.
    let yaw = UnitQuaternion::from_axis_angle(&Vector3::y_axis(), azimuth);
    // Tilt the object's top towards the camera: about camera x by +e, its up axis goes from
    // (0, −1, 0) to (0, −cos e, −sin e) (image up and towards the camera).
    let tilt = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), elevation);
    let roll_q = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), roll);
    // Object y up → camera −y (image up).
    let flip = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f32::consts::PI);
    roll_q * tilt * flip * yaw
}

impl<'a> PairMaker<'a> {
    /// A pair maker for `spec` whose targets are renders of `canonical` (build the
    /// [`LodMesh`] once and share it between pair makers: it costs a simplification).
    pub fn new(spec: &'a DatagenSpec, canonical: &'a LodMesh) -> Self {
        let px = spec.crop_px as u32;
        let mut canonical_raster = Rasterizer::new();
        canonical_raster.set_back_face_culling(canonical.full().check_closed().is_ok());
        PairMaker {
            spec,
            canonical,
            table: box_mesh(Vector3::new(3.0, 0.02, 3.0)),
            k: Intrinsics::NOCS_REAL,
            raster: Rasterizer::new(),
            canonical_raster,
            window: DepthBuffer::new(1, 1),
            crop: DepthBuffer::new(px, px),
            window_mm: Vec::new(),
            normalised: vec![0.0; spec.crop_px * spec.crop_px],
            noise: [NoiseModel::structured_light(), NoiseModel::active_stereo()],
            scratch: None,
            roi_jitter: 0.04,
            size_jitter: (0.9, 1.1),
        }
    }

    /// The intrinsics of the canonical crop: `crop_px` pixels span `side_per_size` at `z0`.
    pub fn canonical_intrinsics(&self) -> Intrinsics {
        let px = self.spec.crop_px as f32;
        let f = px * self.spec.z0 / self.spec.side_per_size;
        Intrinsics {
            fx: f,
            fy: f,
            cx: (px - 1.0) / 2.0,
            cy: (px - 1.0) / 2.0,
            width: self.spec.crop_px as u32,
            height: self.spec.crop_px as u32,
        }
    }

    /// Render the clean canonical crop at allocentric rotation `allo` into `out` (normalised).
    pub fn render_canonical(&mut self, allo: &UnitQuaternion<f32>, out: &mut [f32]) {
        let k = self.canonical_intrinsics();
        self.crop.clear();
        let pose = ObjectPose::new(*allo, Vector3::new(0.0, 0.0, self.spec.z0), 1.0);
        let mesh = self.canonical.select(&k, &pose);
        self.canonical_raster
            .draw(&mut self.crop, &k, mesh, &pose, 1);
        out.copy_from_slice(&self.crop.depth_m);
        normalise_rendered(out, self.spec.z0, 1.0);
    }

    /// Make one pair from `shape` with `clutter` around it.
    ///
    /// # Errors
    /// The noise model rejects the window (a size mismatch: a bug).
    pub fn make(
        &mut self,
        shape: &TrainingShape,
        clutter: &[&TrainingShape],
        rng: &mut Rng,
        rows: PairRows<'_>,
    ) -> crate::Result<()> {
        let s = shape.size_m;
        let allo = random_view(rng);
        rows.rotation
            .copy_from_slice(&[allo.w, allo.i, allo.j, allo.k]);
        // Object centre somewhere in the image at 0.4–1.5 m.
        let z = rng.range(0.4, 1.5).max(1.6 * s);
        let (u, v) = (rng.range(120.0, 520.0), rng.range(90.0, 390.0));
        let t = self.k.backproject(u, v, z).coords;
        let ego = egocentric_from_allocentric(&allo, &t);
        let pose = ObjectPose::new(ego, t, s);
        let up = ego * Vector3::y();

        // RoI of a jittered hypothesis (as a particle near the truth would see it).
        let side_px = self.k.fx * self.spec.side_per_size * s / z;
        let j = self.roi_jitter;
        let uj = u + rng.normal(0.0, j * side_px);
        let vj = v + rng.normal(0.0, j * side_px);
        let zj = z + rng.normal(0.0, j * s);
        let sj = s * rng.range(self.size_jitter.0, self.size_jitter.1);
        let Some(roi) = Roi::of_hypothesis(&self.k, uj, vj, zj, sj, self.spec.side_per_size) else {
            return Ok(());
        };
        // Render the window at the sensor's resolution (clipped to the image), add noise.
        let x0 = roi.u0.floor().max(0.0) as u32;
        let y0 = roi.v0.floor().max(0.0) as u32;
        let x1 = ((roi.u0 + roi.width_px).ceil() as u32).min(self.k.width);
        let y1 = ((roi.v0 + roi.height_px).ceil() as u32).min(self.k.height);
        let (ww, wh) = (x1.saturating_sub(x0).max(1), y1.saturating_sub(y0).max(1));
        let kw = self.k.crop(x0 as f32, y0 as f32, 1.0, ww, wh);
        if self.window.width != ww || self.window.height != wh {
            self.window = DepthBuffer::new(ww, wh);
        }
        self.window.clear();
        // The table under the object, normal along the object's up axis.
        let bottom = t - up * (0.5 * s * y_extent(&shape.mesh));
        let table_pose = ObjectPose::new(ego, bottom - up * 0.01, 1.0);
        if rng.chance(0.85) {
            self.raster
                .draw(&mut self.window, &kw, &self.table, &table_pose, 0);
        }
        self.raster
            .draw(&mut self.window, &kw, &shape.mesh, &pose, 1);
        for (n, other) in clutter.iter().enumerate() {
            // Neighbours on the table around the target; some in front of it.
            let ang = rng.range(0.0, std::f32::consts::TAU);
            let dist = s * 0.5 + other.size_m * rng.range(0.3, 0.9);
            let side = ego * Vector3::new(ang.cos(), 0.0, ang.sin()) * dist;
            let yaw = UnitQuaternion::from_axis_angle(
                &Vector3::y_axis(),
                rng.range(0.0, std::f32::consts::TAU),
            );
            let h = 0.5 * other.size_m * y_extent(&other.mesh);
            let centre = bottom + side + up * h;
            let p = ObjectPose::new(ego * yaw, centre, other.size_m);
            self.raster
                .draw(&mut self.window, &kw, &other.mesh, &p, 2 + n as u16);
        }
        let model = &self.noise[rng.below(2)];
        let reuse = matches!(&self.scratch, Some((w, h, _)) if *w == ww && *h == wh);
        if !reuse {
            self.scratch = Some((ww, wh, NoiseScratch::new(ww, wh)));
        }
        if let Some((_, _, scratch)) = self.scratch.as_mut() {
            model.apply(&mut self.window.depth_m, &kw, rng, scratch)?;
        }
        self.window_mm.clear();
        self.window_mm
            .extend(self.window.depth_m.iter().map(|&d| depth_to_mm(d)));
        let local = Roi {
            u0: roi.u0 - x0 as f32,
            v0: roi.v0 - y0 as f32,
            ..roi
        };
        let view = DepthView {
            width: ww,
            height: wh,
            depth_mm: &self.window_mm,
        };
        let px = self.spec.crop_px;
        crop_normalised(view, &local, zj, sj, px, &mut self.normalised);
        for (o, &x) in rows.input.iter_mut().zip(&self.normalised) {
            *o = (x * 255.0).round() as u8;
        }
        // Visible-object mask at the bin centres.
        for (idx, m) in rows.mask.iter_mut().enumerate() {
            let (i, j) = (idx % px, idx / px);
            let uu = local.u0 + (i as f32 + 0.5) * local.width_px / px as f32 - 0.5;
            let vv = local.v0 + (j as f32 + 0.5) * local.height_px / px as f32 - 0.5;
            let (xi, yi) = (uu.round() as i64, vv.round() as i64);
            *m = (xi >= 0
                && yi >= 0
                && xi < ww as i64
                && yi < wh as i64
                && self.window.instance[yi as usize * ww as usize + xi as usize] == 1)
                as u8;
        }
        let mut target = std::mem::take(&mut self.normalised);
        self.render_canonical(&allo, &mut target);
        for (o, &x) in rows.target.iter_mut().zip(&target) {
            *o = (x * 255.0).round() as u8;
        }
        self.normalised = target;
        Ok(())
    }
}

/// The canonical box height (y extent) of a mesh.
fn y_extent(mesh: &Mesh) -> f32 {
    mesh.bounds()
        .map_or(0.5, |(lo, hi)| (hi.y - lo.y).max(1e-3))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Category;
    use crate::world::shapes;

    #[test]
    fn canonical_targets_through_the_lod_match_the_full_mesh_but_at_the_silhouette() {
        let spec = DatagenSpec::full(Category::Mug);
        let mug = shapes::canonical(Category::Mug);
        let lod = LodMesh::new(&mug.mesh);
        let mut maker = PairMaker::new(&spec, &lod);
        let k = maker.canonical_intrinsics();
        let px = spec.crop_px;
        let mut full_raster = Rasterizer::new();
        full_raster.set_back_face_culling(true);
        let mut full = DepthBuffer::new(px as u32, px as u32);
        let mut lod_crop = vec![0.0f32; px * px];
        let mut rng = Rng::new(11);
        let (mut worst_depth, mut worst_coverage) = (0.0f32, 0);
        let mut level = 0;
        for _ in 0..40 {
            let allo = random_view(&mut rng);
            let pose = ObjectPose::new(allo, Vector3::new(0.0, 0.0, spec.z0), 1.0);
            level = lod.level_for(&k, &pose);
            maker.render_canonical(&allo, &mut lod_crop);
            full.clear();
            full_raster.draw(&mut full, &k, &mug.mesh, &pose, 1);
            let mut reference = full.depth_m.clone();
            normalise_rendered(&mut reference, spec.z0, 1.0);
            let at = |x: i64, y: i64| {
                let inside = (0..px as i64).contains(&x) && (0..px as i64).contains(&y);
                if inside {
                    reference[y as usize * px + x as usize]
                } else {
                    0.0
                }
            };
            let mut coverage = 0;
            for y in 0..px as i64 {
                for x in 0..px as i64 {
                    let (r, l) = (at(x, y), lod_crop[y as usize * px + x as usize]);
                    // An edge pixel: its 3 × 3 neighbourhood in the full render holds empty
                    // pixels or a depth step over 2 % of the size (the rim over the inside).
                    let neighbours = (-1..=1).flat_map(|dy| (-1..=1).map(move |dx| (dx, dy)));
                    let edge = neighbours
                        .map(|(dx, dy)| at(x + dx, y + dy))
                        .any(|n| n == 0.0 || (n - r).abs() > 0.02);
                    if (r > 0.0) != (l > 0.0) {
                        assert!(edge, "coverage changed off the silhouette at ({x}, {y})");
                        coverage += 1;
                    } else if r > 0.0 && !edge {
                        // At an edge the pixel may show another surface: not bound.
                        worst_depth = worst_depth.max((r - l).abs());
                    }
                }
            }
            worst_coverage = worst_coverage.max(coverage);
        }
        // The mug's 8,032 triangles go down to 1,004 (level 3, error 0.0024 units = 0.17 of a
        // crop pixel of 0.896/64 units) when this was written; at least a quarter must go.
        let chosen = &lod.levels()[level];
        assert!(level > 0, "the canonical crop must take a simplified level");
        assert!(4 * chosen.mesh.triangles.len() <= mug.mesh.triangles.len());
        // Off the edges a depth moves by the error over the cosine of the slope; a step of at
        // most 0.02 between neighbours (0.014 units apart) is a slope under 55°, 1/cos < 1.75.
        // Measured 0.0031.
        assert!(
            worst_depth <= 2.0 * chosen.max_error,
            "depth moved by {worst_depth} off the edges, level error {}",
            chosen.max_error
        );
        // Only pixel centres within the error (0.17 px) of the ~200-pixel silhouette can change
        // side: at most ~35; measured 11 in the worst of the 40 views.
        assert!(
            worst_coverage <= 20,
            "{worst_coverage} pixels changed coverage"
        );
    }

    #[test]
    fn random_views_keep_the_object_upright_and_the_top_visible() {
        let mut rng = Rng::new(5);
        for _ in 0..200 {
            let q = random_view(&mut rng);
            let up = q * Vector3::y();
            // Image up (negative camera y) within roll limits, top tilted towards the camera.
            assert!(up.y < 0.2, "{up:?}");
            assert!(up.z <= 1e-3, "{up:?}");
        }
    }
}
