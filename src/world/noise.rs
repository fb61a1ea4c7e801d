//! The sensor noise model: depth-dependent axial noise, disparity quantisation, missing pixels at
//! depth edges and grazing angles, random holes; presets for structured-light and active-stereo
//! cameras. Seeded.
//!
//! [`NoiseModel::apply`] turns a clean rendered depth buffer (row-major, metres along the optical
//! axis, 0 = no data) into what a consumer depth camera would deliver. The stages run in the
//! order a sensor produces them:
//!
//! 1. lateral noise: every pixel reads the clean depth at a slightly shifted position (a smooth
//!    random shift field), so object outlines wobble by a fraction of a pixel to a pixel;
//! 2. missing pixels, decided on the clean geometry: the emitter/second-imager occlusion band
//!    beside near objects (one side only), both sides of depth jumps, and surfaces seen at
//!    grazing angles;
//! 3. axial noise with a depth-dependent σ, part per pixel and part spatially correlated;
//! 4. disparity quantisation `z → f·B / (round(f·B/z · n) / n)`;
//! 5. random elliptical holes (a Poisson number per frame);
//! 6. the working range: depth outside `[min_m, max_m]` becomes 0.
//!
//! Every effect is optional (`None` switches it off) and draws random numbers only when it is on,
//! so [`NoiseModel::none`] leaves both the depth and the generator untouched. The per-pixel
//! stages draw from one random stream per image row (seeded by one draw from the caller's
//! generator), so [`NoiseModel::apply_par`] spreads them over the rayon pool and still gives
//! the same frame bit for bit as [`NoiseModel::apply`].

use crate::geometry::Intrinsics;
use crate::rng::Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// How the standard deviation of the axial (along the optical axis) depth noise grows with depth.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum AxialSigma {
    /// `σ(z) = a + b·(z − z_ref)²`, the form Nguyen, Izadi & Lovell fitted to a Kinect v1
    /// ("Modeling Kinect sensor noise for improved 3D reconstruction and tracking", 3DIMPVT 2012;
    /// their fit: a = 1.2 mm, b = 1.9 mm/m², z_ref = 0.4 m).
    Quadratic {
        /// σ at `z_ref_m`, metres.
        a_m: f32,
        /// Growth, metres of σ per square metre of `(z − z_ref)`.
        b_per_m: f32,
        /// Depth of the minimum σ, metres.
        z_ref_m: f32,
    },
    /// `σ(z) = z² · σ_d / (f · B)`, the RMS depth error of an active stereo camera (Intel,
    /// "Tuning depth cameras for best performance", D400 series: σ_d ≈ 0.08 px on a textured
    /// target). `f` is the rendered image's `fx`.
    Stereo {
        /// Distance between the two imagers, metres.
        baseline_m: f32,
        /// Standard deviation of the matched disparity, pixels.
        disparity_sigma_px: f32,
    },
}

impl AxialSigma {
    /// Standard deviation of the axial noise at depth `z_m`, metres, for focal length `fx` (px).
    pub fn sigma_m(&self, z_m: f32, fx: f32) -> f32 {
        match *self {
            AxialSigma::Quadratic {
                a_m,
                b_per_m,
                z_ref_m,
            } => a_m + b_per_m * (z_m - z_ref_m) * (z_m - z_ref_m),
            AxialSigma::Stereo {
                baseline_m,
                disparity_sigma_px,
            } => z_m * z_m * disparity_sigma_px / (fx * baseline_m),
        }
    }
}

/// Axial noise: `z += σ(z) · (√(1−ρ) · n_pixel + √ρ · n_field)` with unit normals `n_pixel`
/// (independent per pixel) and `n_field` (a smooth field), so the per-pixel σ is exactly σ(z).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AxialNoise {
    pub sigma: AxialSigma,
    /// ρ, the fraction of the noise variance that is spatially correlated, in `[0, 1]`. Both sensor
    /// kinds match blocks of pixels (a correlation window), so neighbouring errors are alike; the
    /// presets' values are a judgement, not a measurement.
    pub correlated_fraction: f32,
    /// Node spacing of the correlated field, pixels (about the matcher's window size).
    pub correlation_cell_px: u32,
}

/// Lateral noise: each pixel reads the clean depth at `(u + δu, v + δv)`, rounded to the nearest
/// pixel, where `δu, δv` are smooth unit-variance fields times `sigma_px`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LateralNoise {
    /// Standard deviation of the shift, pixels (Nguyen et al. 2012 measured ≈ 0.8 px on a
    /// Kinect v1, nearly independent of depth).
    pub sigma_px: f32,
    /// Node spacing of the shift field, pixels.
    pub cell_px: u32,
}

/// Disparity quantisation: `d = f·B/z` is rounded to `1/subpixel_steps` px and converted back.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DisparityQuantisation {
    /// Baseline of the triangulation (projector–camera or imager–imager), metres.
    pub baseline_m: f32,
    /// Disparity steps per pixel: 8 for a Kinect v1 (1/8-px disparity units, Konolige & Mihelich,
    /// "Technical description of Kinect calibration", 2011), 32 for a RealSense D400 (Intel,
    /// "Subpixel linearity improvement for Intel RealSense D400": 1/32-px subpixel resolution).
    pub subpixel_steps: f32,
}

/// The occlusion band beside near objects: the part of the background that the projector
/// (structured light) or the second imager (stereo) cannot see has no depth.
///
/// With the emitter at `+x` (to the right of the depth camera) the band lies on the left of near
/// objects and is `f·|B|·(1/z_near − 1/z_far)` px wide; a negative `emitter_x_m` mirrors it.
/// Mallick, Das & Majumdar ("Characterizations of noise in Kinect depth images: a review", IEEE
/// Sensors J. 2014) describe these shadows as the main source of missing depth at boundaries.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ShadowDropout {
    /// Position of the emitter (or second imager) on the camera's x axis, metres.
    pub emitter_x_m: f32,
    /// Probability that a pixel in the band is dropped (a few survive through interreflections).
    pub drop_prob: f32,
}

/// Missing pixels on both sides of depth jumps (mixed-depth pixels that the sensor's validity
/// checks reject), more on the far side.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EdgeDropout {
    /// A 4-neighbour depth difference above this is a jump, metres.
    pub jump_m: f32,
    /// Drop probability of the pixel on the far side of a jump.
    pub far_prob: f32,
    /// Drop probability of the pixel on the near side of a jump.
    pub near_prob: f32,
}

/// Missing pixels where the surface is seen at a grazing angle: the returned pattern is too
/// stretched to match. The angle is between the viewing ray and the surface normal estimated from
/// the depth gradients; the drop probability ramps linearly from 0 at `start_deg` to `max_prob`
/// at `full_deg`. Nguyen et al. 2012 found Kinect v1 noise and dropouts rising sharply beyond
/// about 60–70°.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GrazingDropout {
    /// Neighbours whose depth differs by more than this belong to another surface (no normal is
    /// estimated there; the edge dropout handles it), metres.
    pub max_step_m: f32,
    pub start_deg: f32,
    pub full_deg: f32,
    pub max_prob: f32,
}

/// Random holes: a Poisson number of filled ellipses per frame with uniformly random centres,
/// orientation, and semi-axes drawn from Gamma(shape, scale) px. The iCaps training augmentation
/// uses Poisson(10) ellipses with Gamma(5, 1) px radii on the object.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RandomHoles {
    /// Mean number of holes per frame.
    pub mean_per_frame: f32,
    /// Gamma shape of each semi-axis.
    pub radius_shape: f32,
    /// Gamma scale of each semi-axis, pixels (mean semi-axis = shape · scale).
    pub radius_scale_px: f32,
}

/// A depth-sensor noise model. See the module docs for the order of the stages.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NoiseModel {
    pub axial: Option<AxialNoise>,
    pub lateral: Option<LateralNoise>,
    pub quantisation: Option<DisparityQuantisation>,
    pub shadow: Option<ShadowDropout>,
    pub edges: Option<EdgeDropout>,
    pub grazing: Option<GrazingDropout>,
    pub holes: Option<RandomHoles>,
    /// Depth nearer than this becomes 0, metres.
    pub min_m: f32,
    /// Depth farther than this becomes 0, metres.
    pub max_m: f32,
}

/// What [`NoiseModel::apply`] did to one frame.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct NoiseStats {
    /// Pixels dropped in the emitter occlusion band.
    pub shadow_px: u32,
    /// Pixels dropped beside depth jumps.
    pub edge_px: u32,
    /// Pixels dropped for a grazing view.
    pub grazing_px: u32,
    /// Holes drawn this frame.
    pub holes: u32,
    /// Valid pixels that the holes cleared.
    pub hole_px: u32,
    /// Pixels cleared for lying outside `[min_m, max_m]` (after noise).
    pub out_of_range_px: u32,
}

/// Why a noise model could not be applied.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum NoiseError {
    /// The depth buffer's length is not `width · height` of the intrinsics.
    #[error("depth buffer holds {found} values, the intrinsics want {expected}")]
    SizeMismatch { expected: usize, found: usize },
    /// A parameter is out of its range.
    #[error("noise model: `{name}` {reason}")]
    InvalidParameter {
        name: &'static str,
        reason: &'static str,
    },
}

/// Caller-owned per-frame temporaries of [`NoiseModel::apply`].
///
/// Buffers grow on first use for an image size and cell size and are reused afterwards, so
/// `apply` allocates nothing once the scratch has seen a frame of that size.
#[derive(Debug, Clone, Default)]
pub struct NoiseScratch {
    /// Copy of the depth before the lateral shift.
    source: Vec<f32>,
    /// Per-pixel drop decision (a `Flag` value).
    flags: Vec<u8>,
    /// Coarse unit-normal fields: lateral u, lateral v, axial.
    grid: [Vec<f32>; 3],
    /// Per-column and per-row bilinear lookup of the lateral and of the axial field.
    columns: [Vec<Tap>; 2],
    rows: [Vec<Tap>; 2],
}

/// One axis of a bilinear lookup: the lower node and the weights of it and the next node, each
/// multiplied by `1/√(w0² + w1²)` (the factor that restores unit variance after interpolating
/// independent unit normals).
#[derive(Debug, Clone, Copy, Default)]
struct Tap {
    node: u32,
    c0: f32,
    c1: f32,
}

/// Per-pixel bits of the dropout stage: classes first, then the decision.
mod flag {
    pub const KEEP: u8 = 0;
    pub const NEAR_EDGE: u8 = 1;
    pub const FAR_EDGE: u8 = 2;
    pub const SHADOW: u8 = 4;
    pub const DROP_SHADOW: u8 = 0x10;
    pub const DROP_EDGE: u8 = 0x20;
    pub const DROP_GRAZING: u8 = 0x40;
    pub const DROPPED: u8 = DROP_SHADOW | DROP_EDGE | DROP_GRAZING;
}

impl NoiseScratch {
    /// Scratch with its full-frame buffers allocated for a `width × height` image.
    pub fn new(width: u32, height: u32) -> Self {
        let n = width as usize * height as usize;
        NoiseScratch {
            source: Vec::with_capacity(n),
            flags: Vec::with_capacity(n),
            grid: Default::default(),
            columns: [
                Vec::with_capacity(width as usize),
                Vec::with_capacity(width as usize),
            ],
            rows: [
                Vec::with_capacity(height as usize),
                Vec::with_capacity(height as usize),
            ],
        }
    }
}

impl NoiseModel {
    /// A model that changes nothing (and draws no random numbers).
    pub fn none() -> Self {
        NoiseModel {
            axial: None,
            lateral: None,
            quantisation: None,
            shadow: None,
            edges: None,
            grazing: None,
            holes: None,
            min_m: 0.0,
            max_m: f32::MAX,
        }
    }

    /// A PrimeSense-class structured-light camera (Kinect v1, Asus Xtion, Structure Sensor; the
    /// REAL275 recordings come from a Structure Sensor).
    ///
    /// Axial σ ≈ 1.5 mm at 0.5 m and ≈ 8 mm at 1.5 m (the Nguyen et al. form with a steeper `b`
    /// than their single-device fit, for the noisier units and the sensor of REAL275), 1/8-px
    /// disparity steps on a 75 mm baseline, a projector shadow on the left of near objects,
    /// 0.4–3.5 m range (Structure Sensor specification).
    pub fn structured_light() -> Self {
        NoiseModel {
            axial: Some(AxialNoise {
                sigma: AxialSigma::Quadratic {
                    a_m: 0.00145,
                    b_per_m: 0.0054,
                    z_ref_m: 0.4,
                },
                correlated_fraction: 0.3,
                correlation_cell_px: 8,
            }),
            lateral: Some(LateralNoise {
                sigma_px: 0.8,
                cell_px: 4,
            }),
            quantisation: Some(DisparityQuantisation {
                baseline_m: 0.075,
                subpixel_steps: 8.0,
            }),
            shadow: Some(ShadowDropout {
                emitter_x_m: 0.075,
                drop_prob: 0.95,
            }),
            edges: Some(EdgeDropout {
                jump_m: 0.03,
                far_prob: 0.6,
                near_prob: 0.2,
            }),
            grazing: Some(GrazingDropout {
                max_step_m: 0.03,
                start_deg: 65.0,
                full_deg: 85.0,
                max_prob: 0.9,
            }),
            holes: Some(RandomHoles {
                mean_per_frame: 10.0,
                radius_shape: 5.0,
                radius_scale_px: 1.0,
            }),
            min_m: 0.4,
            max_m: 3.5,
        }
    }

    /// A RealSense-D435-class active stereo camera: 50 mm baseline, σ_d = 0.08 px (so σ(z) grows
    /// with z², 2.7 mm at 1 m for fx = 591 px), 1/32-px disparity steps, an occlusion band on
    /// the left of near objects (the right imager's blind spot), 0.28–3 m (Intel D435 datasheet:
    /// min-Z 0.28 m at 1280×720; recommended range up to 3 m).
    pub fn active_stereo() -> Self {
        NoiseModel {
            axial: Some(AxialNoise {
                sigma: AxialSigma::Stereo {
                    baseline_m: 0.050,
                    disparity_sigma_px: 0.08,
                },
                correlated_fraction: 0.5,
                correlation_cell_px: 8,
            }),
            lateral: Some(LateralNoise {
                sigma_px: 0.5,
                cell_px: 4,
            }),
            quantisation: Some(DisparityQuantisation {
                baseline_m: 0.050,
                subpixel_steps: 32.0,
            }),
            shadow: Some(ShadowDropout {
                emitter_x_m: 0.050,
                drop_prob: 0.9,
            }),
            edges: Some(EdgeDropout {
                jump_m: 0.03,
                far_prob: 0.4,
                near_prob: 0.3,
            }),
            grazing: Some(GrazingDropout {
                max_step_m: 0.03,
                start_deg: 70.0,
                full_deg: 85.0,
                max_prob: 0.8,
            }),
            holes: Some(RandomHoles {
                mean_per_frame: 6.0,
                radius_shape: 5.0,
                radius_scale_px: 1.0,
            }),
            min_m: 0.28,
            max_m: 3.0,
        }
    }

    /// Check every parameter's range.
    ///
    /// # Errors
    /// [`NoiseError::InvalidParameter`] naming the first parameter out of range.
    pub fn validate(&self) -> Result<(), NoiseError> {
        fn check(ok: bool, name: &'static str, reason: &'static str) -> Result<(), NoiseError> {
            if ok {
                Ok(())
            } else {
                Err(NoiseError::InvalidParameter { name, reason })
            }
        }
        let prob = |p: f32| (0.0..=1.0).contains(&p);
        let positive = |x: f32| x > 0.0 && x.is_finite();
        if let Some(a) = &self.axial {
            match a.sigma {
                AxialSigma::Quadratic { a_m, b_per_m, .. } => {
                    check(
                        a_m >= 0.0 && a_m.is_finite(),
                        "axial.sigma.a_m",
                        "must be >= 0",
                    )?;
                    check(
                        b_per_m >= 0.0 && b_per_m.is_finite(),
                        "axial.sigma.b_per_m",
                        "must be >= 0",
                    )?;
                }
                AxialSigma::Stereo {
                    baseline_m,
                    disparity_sigma_px,
                } => {
                    check(
                        positive(baseline_m),
                        "axial.sigma.baseline_m",
                        "must be > 0",
                    )?;
                    check(
                        disparity_sigma_px >= 0.0 && disparity_sigma_px.is_finite(),
                        "axial.sigma.disparity_sigma_px",
                        "must be >= 0",
                    )?;
                }
            }
            check(
                prob(a.correlated_fraction),
                "axial.correlated_fraction",
                "must be in [0, 1]",
            )?;
            check(
                a.correlation_cell_px >= 1,
                "axial.correlation_cell_px",
                "must be >= 1",
            )?;
        }
        if let Some(l) = &self.lateral {
            check(
                l.sigma_px >= 0.0 && l.sigma_px < 100.0,
                "lateral.sigma_px",
                "must be in [0, 100)",
            )?;
            check(l.cell_px >= 1, "lateral.cell_px", "must be >= 1")?;
        }
        if let Some(q) = &self.quantisation {
            check(
                positive(q.baseline_m),
                "quantisation.baseline_m",
                "must be > 0",
            )?;
            check(
                positive(q.subpixel_steps),
                "quantisation.subpixel_steps",
                "must be > 0",
            )?;
        }
        if let Some(s) = &self.shadow {
            check(
                s.emitter_x_m != 0.0 && s.emitter_x_m.is_finite(),
                "shadow.emitter_x_m",
                "must be non-zero",
            )?;
            check(prob(s.drop_prob), "shadow.drop_prob", "must be in [0, 1]")?;
        }
        if let Some(e) = &self.edges {
            check(positive(e.jump_m), "edges.jump_m", "must be > 0")?;
            check(prob(e.far_prob), "edges.far_prob", "must be in [0, 1]")?;
            check(prob(e.near_prob), "edges.near_prob", "must be in [0, 1]")?;
        }
        if let Some(g) = &self.grazing {
            check(
                g.start_deg >= 0.0 && g.start_deg < g.full_deg && g.full_deg <= 90.0,
                "grazing",
                "needs 0 <= start_deg < full_deg <= 90",
            )?;
            check(prob(g.max_prob), "grazing.max_prob", "must be in [0, 1]")?;
            check(positive(g.max_step_m), "grazing.max_step_m", "must be > 0")?;
        }
        if let Some(h) = &self.holes {
            check(
                h.mean_per_frame >= 0.0 && h.mean_per_frame.is_finite(),
                "holes.mean_per_frame",
                "must be >= 0",
            )?;
            check(
                positive(h.radius_shape),
                "holes.radius_shape",
                "must be > 0",
            )?;
            check(
                positive(h.radius_scale_px),
                "holes.radius_scale_px",
                "must be > 0",
            )?;
        }
        check(
            self.min_m >= 0.0 && self.min_m < self.max_m,
            "min_m",
            "needs 0 <= min_m < max_m",
        )
    }

    /// Apply the model to one rendered depth frame in place (metres, 0 = no data, row-major,
    /// `k.width × k.height`).
    ///
    /// Allocation-free once `scratch` has seen a frame of this size; called once per rendered
    /// frame, on the calling thread. The same model, input and `rng` state give the same output
    /// bit for bit, and the same as [`NoiseModel::apply_par`].
    ///
    /// # Errors
    /// [`NoiseError::SizeMismatch`] if `depth_m.len() != k.pixel_count()`; the depth is then left
    /// untouched.
    pub fn apply(
        &self,
        depth_m: &mut [f32],
        k: &Intrinsics,
        rng: &mut Rng,
        scratch: &mut NoiseScratch,
    ) -> Result<NoiseStats, NoiseError> {
        self.run(depth_m, k, rng, scratch, false)
    }

    /// [`NoiseModel::apply`] with the per-pixel stages split over bands of rows on the rayon
    /// pool: the output is bit-identical (every row draws from its own stream, seeded from
    /// `rng`). For dataset generation; the scheduling may allocate, so not for the hot path.
    ///
    /// # Errors
    /// As [`NoiseModel::apply`].
    pub fn apply_par(
        &self,
        depth_m: &mut [f32],
        k: &Intrinsics,
        rng: &mut Rng,
        scratch: &mut NoiseScratch,
    ) -> Result<NoiseStats, NoiseError> {
        self.run(depth_m, k, rng, scratch, true)
    }

    fn run(
        &self,
        depth_m: &mut [f32],
        k: &Intrinsics,
        rng: &mut Rng,
        scratch: &mut NoiseScratch,
        parallel: bool,
    ) -> Result<NoiseStats, NoiseError> {
        let (w, h) = (k.width as usize, k.height as usize);
        if depth_m.len() != w * h {
            return Err(NoiseError::SizeMismatch {
                expected: w * h,
                found: depth_m.len(),
            });
        }
        let dropout = self.shadow.is_some() || self.edges.is_some() || self.grazing.is_some();
        // One draw seeds the per-row streams of this frame, so rows can run in any order.
        let seed = if dropout || self.axial.is_some() {
            rng.next_u64()
        } else {
            0
        };
        let mut counts = Counts::default();
        if let Some(lateral) = &self.lateral {
            shift_laterally(lateral, depth_m, w, h, rng, scratch, parallel);
        }
        if dropout {
            self.classify_edges_and_shadows(depth_m, w, k.fx, scratch, parallel);
            counts = counts + self.drop_pixels(depth_m, k, seed, scratch, parallel);
        }
        counts = counts + self.perturb_quantise_and_range(depth_m, k, rng, seed, scratch, parallel);
        let mut stats = NoiseStats {
            shadow_px: counts.shadow,
            edge_px: counts.edge,
            grazing_px: counts.grazing,
            out_of_range_px: counts.out_of_range,
            ..NoiseStats::default()
        };
        if let Some(holes) = &self.holes {
            punch_holes(holes, depth_m, w, h, rng, &mut stats);
        }
        Ok(stats)
    }

    /// Axial noise, disparity quantisation and the range check, fused into one pass.
    fn perturb_quantise_and_range(
        &self,
        depth_m: &mut [f32],
        k: &Intrinsics,
        rng: &mut Rng,
        seed: u64,
        scratch: &mut NoiseScratch,
        parallel: bool,
    ) -> Counts {
        let (w, h) = (k.width as usize, k.height as usize);
        let (min_m, max_m) = (self.min_m, self.max_m);
        let axial = self.axial.as_ref();
        let rho = axial.map_or(0.0, |a| a.correlated_fraction.clamp(0.0, 1.0));
        let (white_gain, field_gain) = ((1.0 - rho).sqrt(), rho.sqrt());
        let correlated = axial.is_some() && rho > 0.0;
        let cell = axial.map_or(1, |a| a.correlation_cell_px.max(1) as usize);
        let stride = node_count(w, cell);
        if correlated {
            draw_field(&mut scratch.grid[2], w, h, cell, rng);
            fill_taps(&mut scratch.columns[1], w, cell);
            fill_taps(&mut scratch.rows[1], h, cell);
        }
        // Quantised depth is f·B·n / round(f·B·n / z).
        let fbn = self
            .quantisation
            .map(|q| k.fx * q.baseline_m * q.subpixel_steps);
        let (grid, columns, rows) = (&scratch.grid[2], &scratch.columns[1], &scratch.rows[1]);
        rows_mut(parallel, depth_m, w, |v, zrow| {
            let mut rng = Rng::derive(seed, &[STREAM_AXIAL, v as u64]);
            let mut field = correlated.then(|| RowSampler::new(grid, stride, rows[v]));
            let mut out_of_range = 0;
            for (u, z) in zrow.iter_mut().enumerate() {
                if *z == 0.0 {
                    continue;
                }
                if let Some(a) = axial {
                    let mut n = white_gain * fast_normal(&mut rng);
                    if let Some(f) = &mut field {
                        n += field_gain * f.at(&columns[u]);
                    }
                    *z += a.sigma.sigma_m(*z, k.fx) * n;
                }
                if let Some(fbn) = fbn
                    && *z > 0.0
                {
                    // Clamped into the exact range of `round_to_int`; so small a depth is then
                    // cleared by the range check.
                    let steps = round_to_int((fbn / *z).min(4.0e6)) as f32;
                    *z = if steps > 0.0 { fbn / steps } else { 0.0 };
                }
                // `!(in range)` also clears NaN and the negative depth that noise may produce.
                if !(*z >= min_m && *z <= max_m && *z > 0.0) {
                    *z = 0.0;
                    out_of_range += 1;
                }
            }
            Counts {
                out_of_range,
                ..Counts::default()
            }
        })
    }

    /// Mark, on the (shifted, still noise-free) depth, the pixels beside depth jumps and in the
    /// emitter occlusion band (bits of [`flag`] in `scratch.flags`); each row marks only its own
    /// pixels.
    fn classify_edges_and_shadows(
        &self,
        depth_m: &[f32],
        w: usize,
        fx: f32,
        scratch: &mut NoiseScratch,
        parallel: bool,
    ) {
        let h = depth_m.len() / w;
        scratch.flags.resize(w * h, flag::KEEP);
        rows_mut(parallel, &mut scratch.flags, w, |v, frow| {
            frow.fill(flag::KEEP);
            let row = &depth_m[v * w..][..w];
            if let Some(e) = &self.edges {
                // The bit this pixel gets from a neighbour across a jump, branch-free:
                // NEAR_EDGE (1) if it is the nearer of the two, FAR_EDGE (2) if the farther.
                let j = e.jump_m;
                let bit = |z: f32, n: f32| {
                    let jump = u8::from((z > 0.0) & (n > 0.0) & ((z - n).abs() > j));
                    jump * (flag::FAR_EDGE - u8::from(z < n))
                };
                // Out of the image a pixel is its own neighbour (no jump).
                let above = if v > 0 {
                    &depth_m[(v - 1) * w..][..w]
                } else {
                    row
                };
                let below = depth_m.get((v + 1) * w..(v + 2) * w).unwrap_or(row);
                for u in 0..w {
                    let z = row[u];
                    let (l, r) = (row[u.saturating_sub(1)], row[(u + 1).min(w - 1)]);
                    frow[u] = bit(z, l) | bit(z, r) | bit(z, above[u]) | bit(z, below[u]);
                }
            }
            if let Some(s) = &self.shadow {
                // In the emitter's view a pixel at column u and depth z sits at e = u − f·B/z
                // (emitter at +x). Scanning from the emitter's side, a pixel is hidden when a
                // pixel nearer that side already reached a smaller e. B < 0 mirrors the row.
                let fb = fx * s.emitter_x_m.abs();
                let mut extreme = f32::INFINITY;
                let mut visit = |u: usize, mirrored_u: f32| {
                    let z = row[u];
                    if z > 0.0 {
                        let e = mirrored_u - fb / z;
                        if e > extreme {
                            frow[u] |= flag::SHADOW;
                        } else {
                            extreme = e;
                        }
                    }
                };
                if s.emitter_x_m > 0.0 {
                    (0..w).rev().for_each(|u| visit(u, u as f32));
                } else {
                    (0..w).for_each(|u| visit(u, -(u as f32)));
                }
            }
            Counts::default()
        });
    }

    /// Draw the drops (edge and shadow classes from `scratch.flags`, grazing views from the
    /// depth), then clear the dropped pixels.
    fn drop_pixels(
        &self,
        depth_m: &mut [f32],
        k: &Intrinsics,
        seed: u64,
        scratch: &mut NoiseScratch,
        parallel: bool,
    ) -> Counts {
        let (w, h) = (k.width as usize, k.height as usize);
        let shadow_p = self.shadow.map_or(0.0, |s| s.drop_prob);
        let (far_p, near_p) = self.edges.map_or((0.0, 0.0), |e| (e.far_prob, e.near_prob));
        let grazing = self.grazing.map(|g| {
            let cos_start = g.start_deg.to_radians().cos();
            let cos_full = g.full_deg.to_radians().cos();
            (cos_start, cos_full, g.max_prob, g.max_step_m)
        });
        let flat = grazing.map_or(0.0, |(cos_start, ..)| flat_limit(k, cos_start));
        // (probability, cause) for each combination of the class bits NEAR_EDGE | FAR_EDGE | SHADOW.
        let mut by_class = [(0.0f32, flag::KEEP); 8];
        for (bits, entry) in by_class.iter_mut().enumerate() {
            for (bit, prob, why) in [
                (flag::SHADOW, shadow_p, flag::DROP_SHADOW),
                (flag::FAR_EDGE, far_p, flag::DROP_EDGE),
                (flag::NEAR_EDGE, near_p, flag::DROP_EDGE),
            ] {
                if bits as u8 & bit != 0 && prob > entry.0 {
                    *entry = (prob, why);
                }
            }
        }
        let depth: &[f32] = depth_m;
        let counts = rows_mut(parallel, &mut scratch.flags, w, |v, frow| {
            let mut rng = Rng::derive(seed, &[STREAM_DROP, v as u64]);
            let interior_row = v > 0 && v + 1 < h;
            let mut counts = Counts::default();
            for (u, f) in frow.iter_mut().enumerate() {
                let (mut p, mut cause) = (0.0, flag::KEEP);
                if depth[v * w + u] > 0.0 {
                    (p, cause) = by_class[usize::from(*f & 7)];
                    if let Some((cos_start, cos_full, max_prob, max_step_m)) = grazing
                        && interior_row
                        && let Some((num, den)) = view_cosine_sq(depth, k, u, v, max_step_m, flat)
                        && num < cos_start * cos_start * den
                    {
                        let cos = (num / den).sqrt();
                        let pg = max_prob * ((cos_start - cos) / (cos_start - cos_full)).min(1.0);
                        if pg > p {
                            (p, cause) = (pg, flag::DROP_GRAZING);
                        }
                    }
                }
                *f = if p > 0.0 && rng.chance(p) {
                    match cause {
                        flag::DROP_SHADOW => counts.shadow += 1,
                        flag::DROP_EDGE => counts.edge += 1,
                        _ => counts.grazing += 1,
                    }
                    cause
                } else {
                    flag::KEEP
                };
            }
            counts
        });
        let flags = &scratch.flags;
        rows_mut(parallel, depth_m, w, |v, zrow| {
            for (z, &f) in zrow.iter_mut().zip(&flags[v * w..][..w]) {
                if f & flag::DROPPED != 0 {
                    *z = 0.0;
                }
            }
            Counts::default()
        });
        counts
    }
}

/// Labels of the per-row random streams.
const STREAM_DROP: u64 = 1;
const STREAM_AXIAL: u64 = 2;

/// Pixel counts of the per-row stages, summed over rows.
#[derive(Debug, Clone, Copy, Default)]
struct Counts {
    shadow: u32,
    edge: u32,
    grazing: u32,
    out_of_range: u32,
}

impl std::ops::Add for Counts {
    type Output = Counts;
    fn add(self, o: Counts) -> Counts {
        Counts {
            shadow: self.shadow + o.shadow,
            edge: self.edge + o.edge,
            grazing: self.grazing + o.grazing,
            out_of_range: self.out_of_range + o.out_of_range,
        }
    }
}

/// Run `f(row index, row)` over the rows (`w` wide) of `data`, in order or on the rayon pool,
/// and sum what the rows return.
fn rows_mut<T: Send>(
    parallel: bool,
    data: &mut [T],
    w: usize,
    f: impl Fn(usize, &mut [T]) -> Counts + Sync + Send,
) -> Counts {
    if parallel {
        // Bands of rows, so a task is worth its scheduling (30 tasks for 480 rows).
        const BAND_ROWS: usize = 16;
        data.par_chunks_mut(w * BAND_ROWS)
            .enumerate()
            .map(|(b, band)| {
                band.chunks_mut(w)
                    .enumerate()
                    .map(|(i, row)| f(b * BAND_ROWS + i, row))
                    .fold(Counts::default(), |a, c| a + c)
            })
            .reduce(Counts::default, |a, b| a + b)
    } else {
        data.chunks_mut(w)
            .enumerate()
            .map(|(v, row)| f(v, row))
            .fold(Counts::default(), |a, b| a + b)
    }
}

/// The largest `fx·|∂z/∂u| + fy·|∂z/∂v|` (over `z`) at which no pixel of the image can be seen at
/// more than the grazing start angle, so [`view_cosine_sq`] can skip the full test there.
///
/// With `G = |(fx·z_u, fy·z_v)|` and `ρ = |(r_x, r_y)|`, `|m|² ≤ G² + (z + G·ρ)²`, so
/// `cos² θ ≥ z² / ((G² + (z + Gρ)²)(1 + ρ²))`; this stays ≥ cos² θ_start while
/// `G ≤ c·z` with `c` the positive root of `(1+ρ²)c² + 2ρc + 1 − 1/((1+ρ²)cos² θ_start) = 0`,
/// taking ρ at the farthest image corner. 0 when even a facing surface there is too oblique.
fn flat_limit(k: &Intrinsics, cos_start: f32) -> f32 {
    let rx = (k.cx + 0.5).max(k.width as f32 - 0.5 - k.cx) / k.fx;
    let ry = (k.cy + 0.5).max(k.height as f32 - 0.5 - k.cy) / k.fy;
    let rho2 = rx * rx + ry * ry;
    let a = 1.0 + rho2;
    let c0 = 1.0 - 1.0 / (a * cos_start * cos_start);
    let disc = rho2 - a * c0;
    if c0 >= 0.0 || disc < 0.0 {
        return 0.0;
    }
    // Slightly inside the root, against rounding.
    0.99 * (-rho2.sqrt() + disc.sqrt()) / a
}

/// cos² of the angle between the viewing ray of pixel `(u, v)` and the surface normal from
/// central depth differences; `None` at the border, next to missing depth, across a jump, or
/// where the gradient is below `flat` (see [`flat_limit`]: certainly not grazing).
///
/// With `P = z·r`, `r = ((u−cx)/fx, (v−cy)/fy, 1)`, the normal `∂P/∂u × ∂P/∂v` is parallel to
/// `m = (−fx·z_u, −fy·z_v, fx·z_u·r_x + fy·z_v·r_y + z)` and `m·r = z`, so
/// `cos² θ = z² / (|m|²·|r|²)`, returned as the fraction `(z², |m|²·|r|²)`.
fn view_cosine_sq(
    depth_m: &[f32],
    k: &Intrinsics,
    u: usize,
    v: usize,
    jump_m: f32,
    flat: f32,
) -> Option<(f32, f32)> {
    let (w, h) = (k.width as usize, k.height as usize);
    if u == 0 || v == 0 || u + 1 >= w || v + 1 >= h {
        return None;
    }
    let i = v * w + u;
    let z = depth_m[i];
    let (zl, zr, zu, zd) = (
        depth_m[i - 1],
        depth_m[i + 1],
        depth_m[i - w],
        depth_m[i + w],
    );
    // Missing neighbours give no normal either way, so this early answer is always right.
    if 0.5 * (k.fx * (zr - zl).abs() + k.fy * (zd - zu).abs()) <= flat * z {
        return None;
    }
    // Non-short-circuit `&`: one branch instead of eight.
    let valid = (zl > 0.0) & (zr > 0.0) & (zu > 0.0) & (zd > 0.0);
    let smooth = ((zl - z).abs() <= jump_m)
        & ((zr - z).abs() <= jump_m)
        & ((zu - z).abs() <= jump_m)
        & ((zd - z).abs() <= jump_m);
    if !(valid & smooth) {
        return None;
    }
    let z_u = 0.5 * (zr - zl);
    let z_v = 0.5 * (zd - zu);
    let rx = (u as f32 - k.cx) * k.fx.recip();
    let ry = (v as f32 - k.cy) * k.fy.recip();
    let m = [
        -k.fx * z_u,
        -k.fy * z_v,
        k.fx * z_u * rx + k.fy * z_v * ry + z,
    ];
    let m_sq = m[0] * m[0] + m[1] * m[1] + m[2] * m[2];
    let r_sq = rx * rx + ry * ry + 1.0;
    Some((z * z, m_sq * r_sq))
}

/// An approximately standard normal value from one 64-bit draw: the Irwin–Hall sum of six
/// 10-bit uniforms, centred and scaled to unit variance. Mean and variance are exact, the excess
/// kurtosis is −0.2 and the tails end at ±4.2σ; it costs a few integer operations where an exact
/// sampler costs a logarithm, which matters at 300,000 draws a frame.
#[inline]
fn fast_normal(rng: &mut Rng) -> f32 {
    const MASK: u64 = 0x3FF;
    // Each term is uniform on {0, …, 1023}: mean 511.5, variance (1024² − 1)/12.
    const MEAN: f32 = 6.0 * 511.5;
    const INV_SD: f32 = 1.0 / 724.077; // 1 / √(6 · (1024² − 1)/12)
    let x = rng.next_u64();
    let sum = (x & MASK)
        + ((x >> 10) & MASK)
        + ((x >> 20) & MASK)
        + ((x >> 30) & MASK)
        + ((x >> 40) & MASK)
        + ((x >> 50) & MASK);
    (sum as f32 - MEAN) * INV_SD
}

/// Fill `values` with independent (approximately) standard normals.
fn fill_normals(values: &mut [f32], rng: &mut Rng) {
    for x in values {
        *x = fast_normal(rng);
    }
}

/// Bilinear lookup taps along one axis of `n` pixels with nodes every `cell` pixels.
fn fill_taps(taps: &mut Vec<Tap>, n: usize, cell: usize) {
    taps.clear();
    for x in 0..n {
        let node = x / cell;
        let w1 = (x % cell) as f32 / cell as f32;
        let w0 = 1.0 - w1;
        let norm = 1.0 / (w0 * w0 + w1 * w1).sqrt();
        taps.push(Tap {
            node: node as u32,
            c0: w0 * norm,
            c1: w1 * norm,
        });
    }
}

/// Number of field nodes along an axis of `n` pixels (one past the last pixel's lower node).
fn node_count(n: usize, cell: usize) -> usize {
    n.saturating_sub(1) / cell + 2
}

/// Draw a unit-variance smooth field on the coarse grid of `grid` (nodes every `cell` px).
fn draw_field(grid: &mut Vec<f32>, w: usize, h: usize, cell: usize, rng: &mut Rng) {
    let n = node_count(w, cell) * node_count(h, cell);
    grid.clear();
    grid.resize(n, 0.0);
    fill_normals(grid, rng);
}

/// Samples one image row of a field: the unit-variance value at each pixel (independent normals
/// on the nodes, interpolated bilinearly and rescaled to unit variance). Walking the row left to
/// right, the vertical interpolation is done once per node pair, not per pixel.
struct RowSampler<'a> {
    grid: &'a [f32],
    stride: usize,
    row: Tap,
    /// The node pair the cached values belong to (`u32::MAX`: none yet) and the vertically
    /// interpolated values at its two columns.
    node: u32,
    left: f32,
    right: f32,
}

impl<'a> RowSampler<'a> {
    fn new(grid: &'a [f32], stride: usize, row: Tap) -> Self {
        RowSampler {
            grid,
            stride,
            row,
            node: u32::MAX,
            left: 0.0,
            right: 0.0,
        }
    }

    #[inline]
    fn at(&mut self, col: &Tap) -> f32 {
        if col.node != self.node {
            let i = self.row.node as usize * self.stride + col.node as usize;
            let (g, s) = (self.grid, self.stride);
            self.left = self.row.c0 * g[i] + self.row.c1 * g[i + s];
            self.right = self.row.c0 * g[i + 1] + self.row.c1 * g[i + s + 1];
            self.node = col.node;
        }
        col.c0 * self.left + col.c1 * self.right
    }
}

/// Round to the nearest integer (ties to even) for `|x| < 2²²`: adding 1.5·2²³ leaves the
/// integer in the low mantissa bits. Three instructions, where `f32::round` is a library call
/// on the baseline x86-64 target and `as` casts saturate.
#[inline]
fn round_to_int(x: f32) -> i32 {
    const MAGIC: f32 = 12_582_912.0;
    (x + MAGIC).to_bits() as i32 - 0x4B40_0000
}

/// Lateral noise: resample the depth through a smooth random shift field (nearest pixel).
fn shift_laterally(
    lateral: &LateralNoise,
    depth_m: &mut [f32],
    w: usize,
    h: usize,
    rng: &mut Rng,
    scratch: &mut NoiseScratch,
    parallel: bool,
) {
    let cell = lateral.cell_px.max(1) as usize;
    let [gu, gv, _] = &mut scratch.grid;
    draw_field(gu, w, h, cell, rng);
    draw_field(gv, w, h, cell, rng);
    for g in [&mut *gu, &mut *gv] {
        g.iter_mut().for_each(|x| *x *= lateral.sigma_px);
    }
    fill_taps(&mut scratch.columns[0], w, cell);
    fill_taps(&mut scratch.rows[0], h, cell);
    scratch.source.clear();
    scratch.source.extend_from_slice(depth_m);
    let stride = node_count(w, cell);
    let (wi, hi) = (w as i32 - 1, h as i32 - 1);
    let (gu, gv): (&[f32], &[f32]) = (gu, gv);
    let (source, columns, rows) = (&scratch.source, &scratch.columns[0], &scratch.rows[0]);
    rows_mut(parallel, depth_m, w, |v, out| {
        let mut su_field = RowSampler::new(gu, stride, rows[v]);
        let mut sv_field = RowSampler::new(gv, stride, rows[v]);
        let vf = v as f32;
        for (u, (z, col)) in out.iter_mut().zip(columns.iter()).enumerate() {
            let su = round_to_int(u as f32 + su_field.at(col)).clamp(0, wi);
            let sv = round_to_int(vf + sv_field.at(col)).clamp(0, hi);
            *z = source[sv as usize * w + su as usize];
        }
        Counts::default()
    });
}

/// Clear a Poisson number of random filled ellipses.
fn punch_holes(
    holes: &RandomHoles,
    depth_m: &mut [f32],
    w: usize,
    h: usize,
    rng: &mut Rng,
    stats: &mut NoiseStats,
) {
    let count = rng.poisson(f64::from(holes.mean_per_frame));
    stats.holes = count;
    let (shape, scale) = (
        f64::from(holes.radius_shape),
        f64::from(holes.radius_scale_px),
    );
    for _ in 0..count {
        let cu = rng.range(-0.5, w as f32 - 0.5);
        let cv = rng.range(-0.5, h as f32 - 0.5);
        let a = (rng.gamma(shape, scale) as f32).max(0.5);
        let b = (rng.gamma(shape, scale) as f32).max(0.5);
        let (sin, cos) = rng.range(0.0, std::f32::consts::PI).sin_cos();
        let reach = a.max(b);
        let u0 = (cu - reach).floor().max(0.0) as usize;
        let v0 = (cv - reach).floor().max(0.0) as usize;
        let u1 = ((cu + reach).ceil().max(0.0) as usize).min(w.saturating_sub(1));
        let v1 = ((cv + reach).ceil().max(0.0) as usize).min(h.saturating_sub(1));
        let (ia2, ib2) = (1.0 / (a * a), 1.0 / (b * b));
        for v in v0..=v1 {
            for u in u0..=u1 {
                let (dx, dy) = (u as f32 - cu, v as f32 - cv);
                let (x, y) = (cos * dx + sin * dy, -sin * dx + cos * dy);
                if x * x * ia2 + y * y * ib2 <= 1.0 {
                    let z = &mut depth_m[v * w + u];
                    if *z != 0.0 {
                        *z = 0.0;
                        stats.hole_px += 1;
                    }
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const K: Intrinsics = Intrinsics::NOCS_REAL;

    fn plane(z: f32) -> Vec<f32> {
        vec![z; K.pixel_count()]
    }

    /// Only the axial noise of `model`.
    fn axial_only(model: NoiseModel) -> NoiseModel {
        NoiseModel {
            axial: model.axial,
            ..NoiseModel::none()
        }
    }

    /// Standard deviation of `noisy − z` over the valid pixels of several frames.
    fn plane_sigma(model: &NoiseModel, z: f32, frames: u64) -> f64 {
        let mut scratch = NoiseScratch::new(K.width, K.height);
        let (mut n, mut s, mut s2) = (0.0f64, 0.0f64, 0.0f64);
        for f in 0..frames {
            let mut d = plane(z);
            let mut rng = Rng::derive(11, &[f]);
            model.apply(&mut d, &K, &mut rng, &mut scratch).unwrap();
            for &x in d.iter().filter(|x| **x > 0.0) {
                let e = f64::from(x - z);
                n += 1.0;
                s += e;
                s2 += e * e;
            }
        }
        let mean = s / n;
        (s2 / n - mean * mean).sqrt()
    }

    #[test]
    fn axial_sigma_on_a_flat_plane_matches_the_model() {
        // 4 frames: ≥ 4800 independent field nodes, so the sampling error of σ is below 2 %.
        for model in [NoiseModel::structured_light(), NoiseModel::active_stereo()] {
            let sigma = model.axial.unwrap().sigma;
            for z in [0.5f32, 1.5] {
                let want = f64::from(sigma.sigma_m(z, K.fx));
                let got = plane_sigma(&axial_only(model), z, 4);
                assert!(
                    (got / want - 1.0).abs() < 0.05,
                    "{sigma:?} at {z} m: σ {got} vs model {want}"
                );
            }
        }
        // The structured-light preset's targets: ≈1.5 mm at 0.5 m and ≈8 mm at 1.5 m.
        let sl = NoiseModel::structured_light().axial.unwrap().sigma;
        assert!((sl.sigma_m(0.5, K.fx) - 0.0015).abs() < 0.0001);
        assert!((sl.sigma_m(1.5, K.fx) - 0.0080).abs() < 0.0002);
    }

    #[test]
    fn noise_and_quantisation_together_match_the_model_within_15_percent() {
        // Quantising after noise adds about Δ²/12 of variance (Δ = the depth step f·B/(n·d²)·… ).
        for model in [NoiseModel::structured_light(), NoiseModel::active_stereo()] {
            let q = model.quantisation.unwrap();
            let m = NoiseModel {
                quantisation: model.quantisation,
                ..axial_only(model)
            };
            for z in [0.5f32, 1.5] {
                let sigma = f64::from(model.axial.unwrap().sigma.sigma_m(z, K.fx));
                let step = f64::from(z * z / (K.fx * q.baseline_m * q.subpixel_steps));
                let want = (sigma * sigma + step * step / 12.0).sqrt();
                let got = plane_sigma(&m, z, 4);
                assert!(
                    (got / want - 1.0).abs() < 0.15,
                    "at {z} m: σ {got} vs {want} (σ_axial {sigma}, step {step})"
                );
            }
        }
    }

    #[test]
    fn quantised_depth_sits_on_disparity_steps() {
        let q = DisparityQuantisation {
            baseline_m: 0.075,
            subpixel_steps: 8.0,
        };
        let model = NoiseModel {
            quantisation: Some(q),
            ..NoiseModel::none()
        };
        // A plane receding from 0.8 m to 1.4 m across the columns: under 1 mm per column, finer
        // than the depth step (1.8 mm at 0.8 m), so every disparity step in between is hit.
        let w = K.width as usize;
        let clean: Vec<f32> = (0..K.pixel_count())
            .map(|i| 0.8 + 0.6 * (i % w) as f32 / (w - 1) as f32)
            .collect();
        let mut d = clean.clone();
        let mut scratch = NoiseScratch::default();
        let mut rng = Rng::new(1);
        model.apply(&mut d, &K, &mut rng, &mut scratch).unwrap();
        let fb = K.fx * q.baseline_m;
        let mut steps = std::collections::BTreeSet::new();
        for (&z, &z0) in d.iter().zip(&clean) {
            let n = f64::from(fb) / f64::from(z) * f64::from(q.subpixel_steps);
            assert!((n - n.round()).abs() < 2e-3, "disparity·8 = {n} at z {z}");
            steps.insert(n.round() as i64);
            // Rounding moves the disparity by at most half a step.
            let d_err = (fb / z - fb / z0).abs();
            assert!(d_err <= 0.5 / q.subpixel_steps + 1e-4, "{d_err}");
        }
        // Every step between the two ends is used: (d(0.8) − d(1.4))·8 + 1 values.
        let expected = ((fb / 0.8 * 8.0).round() - (fb / 1.4 * 8.0).round()) as usize + 1;
        assert_eq!(steps.len(), expected);
        // The depth steps z²/(f·B·8) grow with z²: 1.8 mm at 0.8 m, 5.5 mm at 1.4 m. The first
        // and the last 40 columns each span 37.6 mm of the plane: ≈ 21 and ≈ 7 distinct values.
        let distinct = |cols: std::ops::Range<usize>| {
            let mut v: Vec<u32> = d[cols].iter().map(|z| z.to_bits()).collect();
            v.dedup();
            v.len()
        };
        let (near, far) = (distinct(0..40), distinct(w - 40..w));
        assert!((19..=23).contains(&near), "{near} values near");
        assert!((6..=9).contains(&far), "{far} values far");
    }

    /// A 1.0 m plane with a fronto-parallel box face at 0.8 m over columns 200..400, rows 150..330.
    fn box_on_plane() -> Vec<f32> {
        let w = K.width as usize;
        (0..K.pixel_count())
            .map(|i| {
                let (u, v) = (i % w, i / w);
                if (200..400).contains(&u) && (150..330).contains(&v) {
                    0.8
                } else {
                    1.0
                }
            })
            .collect()
    }

    #[test]
    fn edges_and_the_shadow_band_are_dropped_and_the_flat_interior_is_not() {
        let model = NoiseModel {
            shadow: Some(ShadowDropout {
                emitter_x_m: 0.075,
                drop_prob: 0.95,
            }),
            edges: Some(EdgeDropout {
                jump_m: 0.03,
                far_prob: 0.6,
                near_prob: 0.2,
            }),
            ..NoiseModel::none()
        };
        let mut d = box_on_plane();
        let mut rng = Rng::new(5);
        let stats = model
            .apply(&mut d, &K, &mut rng, &mut NoiseScratch::default())
            .unwrap();
        let w = K.width as usize;
        let dropped = |u: usize, v: usize| d[v * w + u] == 0.0;
        // Shadow band width f·B·(1/0.8 − 1/1.0) = 591·0.075·0.25 ≈ 11.1 px, left of the box.
        let band = (K.fx * 0.075 * (1.0 / 0.8 - 1.0)) as usize;
        let (mut in_band, mut band_px) = (0, 0);
        for v in 150..330 {
            for u in 200 - band..200 {
                band_px += 1;
                in_band += dropped(u, v) as u32;
            }
        }
        let frac = in_band as f32 / band_px as f32;
        assert!(
            (0.92..=0.98).contains(&frac),
            "shadow band drop rate {frac}"
        );
        // The right edge of the box: far-side pixel (u = 400) dropped with p = 0.6, near-side
        // (u = 399) with 0.2; nothing two pixels further out or in.
        let col_rate = |u: usize| (160..320).filter(|&v| dropped(u, v)).count() as f32 / 160.0;
        assert!((0.45..0.75).contains(&col_rate(400)), "{}", col_rate(400));
        assert!((0.1..0.3).contains(&col_rate(399)), "{}", col_rate(399));
        assert_eq!(col_rate(402), 0.0);
        assert_eq!(col_rate(397), 0.0);
        // Flat interiors: nothing dropped on the box face or on the plane away from the box.
        for v in (0..480).step_by(3) {
            for u in (0..640).step_by(3) {
                let inside_face = (202..398).contains(&u) && (152..328).contains(&v);
                let far_from_box = !(180..410).contains(&u) || !(140..340).contains(&v);
                if inside_face || far_from_box {
                    assert!(!dropped(u, v), "dropped at ({u}, {v})");
                }
            }
        }
        assert!(stats.shadow_px > 1500 && stats.edge_px > 200, "{stats:?}");
        // A mirrored emitter puts the band on the right.
        let mirrored = NoiseModel {
            shadow: Some(ShadowDropout {
                emitter_x_m: -0.075,
                drop_prob: 1.0,
            }),
            ..NoiseModel::none()
        };
        let mut d = box_on_plane();
        mirrored
            .apply(&mut d, &K, &mut rng, &mut NoiseScratch::default())
            .unwrap();
        assert!((400..400 + band).all(|u| d[200 * w + u] == 0.0));
        assert!(d[200 * w + 400 + band + 1] != 0.0 && d[200 * w + 195] != 0.0);
    }

    #[test]
    fn grazing_surfaces_lose_pixels_and_facing_surfaces_do_not() {
        // A generous step limit: at 86° neighbouring depths differ by up to 5 cm here, which the
        // presets (3 cm) leave to the edge dropout.
        let g = GrazingDropout {
            max_step_m: 0.1,
            start_deg: 65.0,
            full_deg: 85.0,
            max_prob: 1.0,
        };
        let model = NoiseModel {
            grazing: Some(g),
            ..NoiseModel::none()
        };
        // A plane through (0, 0, 1) whose normal makes angle α with the optical axis (tilted
        // about the camera's y axis): z(u) = 1 / (1 + tan α · (u − cx)/fx).
        let rate = |alpha_deg: f32| {
            let t = alpha_deg.to_radians().tan();
            let w = K.width as usize;
            let mut d: Vec<f32> = (0..K.pixel_count())
                .map(|i| 1.0 / (1.0 + t * ((i % w) as f32 - K.cx) / K.fx))
                .collect();
            let mut rng = Rng::new(9);
            model
                .apply(&mut d, &K, &mut rng, &mut NoiseScratch::default())
                .unwrap();
            // Central columns, where the ray is close to the optical axis.
            let (mut n, mut dropped) = (0, 0);
            for v in 100..380 {
                for u in 310..335 {
                    n += 1;
                    dropped += (d[v * w + u] == 0.0) as u32;
                }
            }
            dropped as f32 / n as f32
        };
        assert_eq!(rate(0.0), 0.0);
        assert_eq!(rate(55.0), 0.0);
        // Near the centre the view angle is ≈ α: 75° is half way up the ramp.
        let mid = rate(75.0);
        assert!((0.4..0.6).contains(&mid), "{mid}");
        assert!(rate(86.0) > 0.95);
    }

    #[test]
    fn the_flat_shortcut_never_hides_a_grazing_view() {
        // Any gradient inside the shortcut's bound, anywhere in the image, views the surface
        // at less than the start angle (checked against the exact cosine).
        let cos_start = 65f32.to_radians().cos();
        let flat = flat_limit(&K, cos_start);
        assert!(flat > 0.5, "{flat}");
        let mut rng = Rng::new(12);
        for _ in 0..100_000 {
            let (u, v, z) = (
                rng.range(0.0, 640.0),
                rng.range(0.0, 480.0),
                rng.range(0.3, 3.0),
            );
            let share = rng.uniform_f32();
            let g = flat * z * rng.uniform_f32();
            let (sx, sy) = (
                if rng.chance(0.5) { 1.0 } else { -1.0 },
                if rng.chance(0.5) { 1.0 } else { -1.0 },
            );
            let (z_u, z_v) = (sx * g * share / K.fx, sy * g * (1.0 - share) / K.fy);
            let (rx, ry) = ((u - K.cx) / K.fx, (v - K.cy) / K.fy);
            let m = [
                -K.fx * z_u,
                -K.fy * z_v,
                K.fx * z_u * rx + K.fy * z_v * ry + z,
            ];
            let m_sq = m[0] * m[0] + m[1] * m[1] + m[2] * m[2];
            let cos_sq = z * z / (m_sq * (rx * rx + ry * ry + 1.0));
            assert!(cos_sq >= cos_start * cos_start, "({u}, {v}): cos² {cos_sq}");
        }
    }

    #[test]
    fn the_number_of_holes_is_poisson_with_the_configured_mean() {
        let holes = RandomHoles {
            mean_per_frame: 10.0,
            radius_shape: 5.0,
            radius_scale_px: 1.0,
        };
        let model = NoiseModel {
            holes: Some(holes),
            ..NoiseModel::none()
        };
        let k = Intrinsics {
            width: 320,
            height: 240,
            ..K
        };
        let mut scratch = NoiseScratch::default();
        let mut rng = Rng::new(3);
        let frames = 2000;
        let (mut s, mut s2, mut px) = (0.0f64, 0.0f64, 0.0f64);
        for _ in 0..frames {
            let mut d = vec![1.0f32; k.pixel_count()];
            let st = model.apply(&mut d, &k, &mut rng, &mut scratch).unwrap();
            assert_eq!(st.hole_px as usize, d.iter().filter(|z| **z == 0.0).count());
            s += f64::from(st.holes);
            s2 += f64::from(st.holes).powi(2);
            px += f64::from(st.hole_px);
        }
        let mean = s / frames as f64;
        let var = s2 / frames as f64 - mean * mean;
        // Standard error of the mean: √(10/2000) = 0.07; 4σ bound.
        assert!((mean - 10.0).abs() < 0.3, "mean {mean}");
        assert!((var / 10.0 - 1.0).abs() < 0.15, "variance {var}");
        // A hole covers about π·E[a]·E[b] = 25π ≈ 78.5 px (less at the border and overlaps).
        let per_hole = px / s;
        assert!((65.0..85.0).contains(&per_hole), "{per_hole} px per hole");
    }

    #[test]
    fn out_of_range_depth_is_cleared() {
        let model = NoiseModel {
            min_m: 0.4,
            max_m: 3.0,
            ..NoiseModel::none()
        };
        let mut d = plane(1.0);
        d[0] = 0.3;
        d[1] = 3.5;
        d[2] = f32::NAN;
        let st = model
            .apply(&mut d, &K, &mut Rng::new(0), &mut NoiseScratch::default())
            .unwrap();
        assert_eq!(&d[..4], &[0.0, 0.0, 0.0, 1.0]);
        assert_eq!(st.out_of_range_px, 3);
    }

    #[test]
    fn same_seed_same_frame_and_another_seed_another() {
        let model = NoiseModel::structured_light();
        let run = |seed: u64| {
            let mut d = box_on_plane();
            let mut s = NoiseScratch::default();
            model
                .apply(&mut d, &K, &mut Rng::new(seed), &mut s)
                .unwrap();
            d.iter().map(|z| z.to_bits()).collect::<Vec<_>>()
        };
        assert_eq!(run(42), run(42));
        let (a, b) = (run(42), run(43));
        let differ = a.iter().zip(&b).filter(|(x, y)| x != y).count();
        assert!(differ > a.len() / 2, "only {differ} pixels differ");
        // The row-parallel path gives the same frame, the same stats and leaves the generator
        // in the same state.
        for model in [NoiseModel::structured_light(), NoiseModel::active_stereo()] {
            let (mut d1, mut d2) = (box_on_plane(), box_on_plane());
            let (mut r1, mut r2) = (Rng::new(5), Rng::new(5));
            let mut s = NoiseScratch::default();
            let s1 = model.apply(&mut d1, &K, &mut r1, &mut s).unwrap();
            let s2 = model.apply_par(&mut d2, &K, &mut r2, &mut s).unwrap();
            assert_eq!(s1, s2);
            assert!(d1.iter().zip(&d2).all(|(x, y)| x.to_bits() == y.to_bits()));
            assert_eq!(r1, r2);
        }
    }

    #[test]
    fn none_is_the_identity_and_draws_nothing() {
        let mut d = box_on_plane();
        d[7] = 0.0;
        let before = d.clone();
        let mut rng = Rng::new(8);
        let st = NoiseModel::none()
            .apply(&mut d, &K, &mut rng, &mut NoiseScratch::default())
            .unwrap();
        assert_eq!(d, before);
        assert_eq!(rng, Rng::new(8));
        assert_eq!(st, NoiseStats::default());
    }

    #[test]
    fn wrong_buffer_size_is_an_error() {
        let mut d = vec![1.0; 10];
        let e = NoiseModel::none()
            .apply(&mut d, &K, &mut Rng::new(0), &mut NoiseScratch::default())
            .unwrap_err();
        assert_eq!(
            e,
            NoiseError::SizeMismatch {
                expected: 307_200,
                found: 10
            }
        );
    }

    #[test]
    fn presets_validate_and_round_trip_through_json_and_toml() {
        for m in [
            NoiseModel::none(),
            NoiseModel::structured_light(),
            NoiseModel::active_stereo(),
        ] {
            m.validate().unwrap();
            let json = serde_json::to_string(&m).unwrap();
            assert_eq!(serde_json::from_str::<NoiseModel>(&json).unwrap(), m);
            let toml_text = toml::to_string(&m).unwrap();
            assert_eq!(toml::from_str::<NoiseModel>(&toml_text).unwrap(), m);
        }
        let mut bad = NoiseModel::structured_light();
        bad.shadow = Some(ShadowDropout {
            emitter_x_m: 0.075,
            drop_prob: 1.5,
        });
        assert_eq!(
            bad.validate().unwrap_err().to_string(),
            "noise model: `shadow.drop_prob` must be in [0, 1]"
        );
        let typo = r#"{"axial":null,"lateral":null,"quantisation":null,"shadow":null,
            "edges":null,"grazing":null,"holes":null,"min_m":0,"max_m":1,"max_mm":2}"#;
        assert!(serde_json::from_str::<NoiseModel>(typo).is_err());
    }

    /// CPU seconds this thread has run (user + system), from `/proc/thread-self/stat`, so the
    /// timing is not inflated by other processes on a shared machine (10 ms resolution: time
    /// many frames).
    fn thread_cpu_s() -> f64 {
        let stat = std::fs::read_to_string("/proc/thread-self/stat").unwrap();
        // Fields after the parenthesised command name; utime and stime are fields 14 and 15.
        let rest = &stat[stat.rfind(')').unwrap() + 2..];
        let f: Vec<&str> = rest.split_whitespace().collect();
        let ticks: f64 = f[11].parse::<f64>().unwrap() + f[12].parse::<f64>().unwrap();
        ticks / 100.0
    }

    /// CPU time of a full 640×480 frame through each preset and each stage alone. Run with
    /// `cargo test --release --lib world::noise -- --ignored --nocapture` (Linux);
    /// `ICAPS_TIMING_FRAMES` sets the frames per case (200), e.g. 1 under callgrind, and
    /// `ICAPS_TIMING_CASE` runs only the cases whose name contains it.
    #[test]
    #[ignore]
    fn time_a_vga_frame() {
        let sl = NoiseModel::structured_light();
        let none = NoiseModel::none();
        let cases = [
            ("structured_light", sl),
            ("active_stereo", NoiseModel::active_stereo()),
            (
                "  lateral only",
                NoiseModel {
                    lateral: sl.lateral,
                    ..none
                },
            ),
            (
                "  shadow only",
                NoiseModel {
                    shadow: sl.shadow,
                    ..none
                },
            ),
            (
                "  edges only",
                NoiseModel {
                    edges: sl.edges,
                    ..none
                },
            ),
            (
                "  grazing only",
                NoiseModel {
                    grazing: sl.grazing,
                    ..none
                },
            ),
            (
                "  axial only",
                NoiseModel {
                    axial: sl.axial,
                    ..none
                },
            ),
            (
                "  quantisation only",
                NoiseModel {
                    quantisation: sl.quantisation,
                    ..none
                },
            ),
            (
                "  holes only",
                NoiseModel {
                    holes: sl.holes,
                    ..none
                },
            ),
        ];
        let clean = box_on_plane();
        let mut d = clean.clone();
        let mut scratch = NoiseScratch::new(K.width, K.height);
        let mut rng = Rng::new(1);
        let only = std::env::var("ICAPS_TIMING_CASE").unwrap_or_default();
        for (name, model) in cases.into_iter().filter(|(n, _)| n.contains(&only)) {
            model.apply(&mut d, &K, &mut rng, &mut scratch).unwrap();
            let frames: u32 =
                std::env::var("ICAPS_TIMING_FRAMES").map_or(200, |f| f.parse().unwrap());
            let t0 = thread_cpu_s();
            let wall = std::time::Instant::now();
            for _ in 0..frames {
                d.copy_from_slice(&clean);
                model.apply(&mut d, &K, &mut rng, &mut scratch).unwrap();
            }
            let seq_ms = wall.elapsed().as_secs_f64() * 1e3 / f64::from(frames);
            let ms = (thread_cpu_s() - t0) * 1e3 / f64::from(frames);
            let wall = std::time::Instant::now();
            for _ in 0..frames {
                d.copy_from_slice(&clean);
                model.apply_par(&mut d, &K, &mut rng, &mut scratch).unwrap();
            }
            let par_ms = wall.elapsed().as_secs_f64() * 1e3 / f64::from(frames);
            println!(
                "{name}: apply {ms:.2} ms CPU ({seq_ms:.2} ms wall) per 640x480 frame (incl. a \
                 1.2 MB copy); apply_par {par_ms:.2} ms wall on {} threads",
                rayon::current_num_threads()
            );
            assert!(ms < 50.0);
        }
    }
}
