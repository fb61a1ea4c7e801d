//! Table-top scenes and hand-held camera sweeps: the generator of our sequences.
//!
//! A scene is a table with 1–4 target objects of given categories and a few distractors,
//! standing upright at random yaw on the table top, seen by a camera that an imaginary person
//! sweeps around the table: 0.4–1.5 m from the objects, at varying speed, with hand jitter, a
//! few abrupt jumps, and dropped frames (gaps in the timestamps). Per frame it renders depth and
//! the true instance mask, applies the sensor noise, runs the simulated detector, and returns a
//! [`FrameData`] with the ground truth of every object.
//!
//! World frame: z up, the table top is the plane z = 0, its centre the origin. Objects stand
//! with their canonical y axis along world z and their box bottom on the table.

use crate::Category;
use crate::dataset::annotation::{
    FrameAnnotation, FrameData, MASK_BACKGROUND, ObjectAnnotation, SceneObject,
};
use crate::geometry::{Intrinsics, ObjectPose};
use crate::mesh::Mesh;
use crate::mesh::render::{DepthBuffer, Rasterizer};
use crate::rng::Rng;
use crate::world::detector::{Detector, DetectorFaults, DetectorTarget};
use crate::world::noise::{NoiseModel, NoiseScratch};
use crate::world::shapes::{Distractor, Shape};
use nalgebra::{Point3, Rotation3, UnitQuaternion, Vector3};
use std::f32::consts::{FRAC_PI_2, TAU};

/// Side lengths of the table top (x, y) and its thickness, metres.
const TABLE_SIZE_M: [f32; 3] = [1.4, 0.9, 0.04];
/// Height of the table top above the floor, metres.
const TABLE_HEIGHT_M: f32 = 0.74;

/// How a scene is made. Every field has a sensible default for the benchmark suites.
#[derive(Debug, Clone)]
pub struct SceneSpec {
    /// Target objects (tracked and evaluated), 1–4.
    pub targets: Vec<Shape>,
    /// Clutter objects (not of the six categories; background in the masks).
    pub distractors: Vec<Distractor>,
    /// Number of frames written (dropped frames are not counted: they are timestamp gaps).
    pub frames: u32,
    /// Nominal frame rate, Hz.
    pub rate_hz: f32,
    pub intrinsics: Intrinsics,
    pub noise: NoiseModel,
    pub faults: DetectorFaults,
    pub sweep: SweepSpec,
    /// What a hand does to the targets during the sequence (none in the benchmark suites).
    pub motions: Vec<TargetMotion>,
    pub seed: u64,
}

/// A target moved during the sequence, as a person would: the sequences that test loss and
/// recovery. Targets are numbered from 0 in [`SceneSpec::targets`] order; frames are frame
/// indices. Positions are on the table (world x, y, metres); objects stay upright.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum TargetMotion {
    /// Slid by `by_m` over frames `[start, end]` (linearly; `start == end` is a jump), and left
    /// there.
    Slide {
        target: usize,
        start: u32,
        end: u32,
        by_m: [f32; 2],
    },
    /// Moved `right_m` to the right in the camera's view (across the line of sight, along the
    /// table) at `frame`, in one frame, and left there.
    Jump {
        target: usize,
        frame: u32,
        right_m: f32,
    },
    /// Taken out of view for frames `[start, end)`, then back where it stood.
    Remove { target: usize, start: u32, end: u32 },
    /// Targets `a` and `b` swap places over frames `[start, end]`, passing side by side
    /// (each swerves `swerve_m` to its own side half-way).
    Swap {
        a: usize,
        b: usize,
        start: u32,
        end: u32,
        swerve_m: f32,
    },
}

impl TargetMotion {
    /// `self` with a [`TargetMotion::Jump`] turned into the [`TargetMotion::Slide`] it is on
    /// `path` (the camera's azimuth at its frame).
    fn resolved(self, path: &[(f64, Waypoint)]) -> TargetMotion {
        match self {
            TargetMotion::Jump {
                target,
                frame,
                right_m,
            } => {
                let a = path
                    .get(frame as usize)
                    .or(path.last())
                    .map_or(0.0, |(_, w)| w.azimuth);
                // The camera sits at azimuth `a` from its look-at point; its right is
                // (−sin a, cos a) on the table (see `camera_pose`).
                TargetMotion::Slide {
                    target,
                    start: frame,
                    end: frame,
                    by_m: [-a.sin() * right_m, a.cos() * right_m],
                }
            }
            other => other,
        }
    }

    /// The share of the motion done at `frame`, in `[0, 1]`.
    fn progress(start: u32, end: u32, frame: u32) -> f32 {
        if frame < start {
            0.0
        } else if frame >= end {
            1.0
        } else {
            (frame - start) as f32 / (end - start) as f32
        }
    }

    /// Where the motions put target `index` at `frame`, from where it was placed (`home`,
    /// world translations of every target); `None` while it is out of view.
    fn apply(
        motions: &[TargetMotion],
        index: usize,
        homes: &[Vector3<f32>],
        frame: u32,
    ) -> Option<Vector3<f32>> {
        let mut at = homes[index];
        for m in motions {
            match *m {
                TargetMotion::Slide {
                    target,
                    start,
                    end,
                    by_m,
                } if target == index => {
                    let t = TargetMotion::progress(start, end, frame);
                    at += Vector3::new(by_m[0], by_m[1], 0.0) * t;
                }
                TargetMotion::Remove { target, start, end }
                    if target == index && (start..end).contains(&frame) =>
                {
                    return None;
                }
                TargetMotion::Swap {
                    a,
                    b,
                    start,
                    end,
                    swerve_m,
                } if (a == index || b == index) && a < homes.len() && b < homes.len() => {
                    let other = if a == index { b } else { a };
                    let t = TargetMotion::progress(start, end, frame);
                    let way = homes[other] - homes[index];
                    let side = Vector3::new(-way.y, way.x, 0.0).normalize() * swerve_m;
                    at += way * t + side * (std::f32::consts::PI * t).sin();
                }
                _ => {}
            }
        }
        Some(at)
    }
}

/// The hand-held camera motion.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SweepSpec {
    /// Range of the camera's distance to the look-at point, metres.
    pub distance_m: (f32, f32),
    /// Range of the camera's elevation above the table plane, degrees.
    pub elevation_deg: (f32, f32),
    /// Total azimuth swept over the sequence, degrees (the sign is drawn).
    pub sweep_deg: (f32, f32),
    /// Standard deviation of the hand jitter: position (metres) and orientation (degrees).
    pub jitter_m: f32,
    pub jitter_deg: f32,
    /// Expected number of abrupt jumps per 100 frames.
    pub jumps_per_100: f32,
    /// Probability that a frame slot is dropped (a timestamp gap).
    pub drop_probability: f32,
}

impl Default for SweepSpec {
    fn default() -> Self {
        SweepSpec {
            distance_m: (0.55, 1.5),
            elevation_deg: (20.0, 65.0),
            sweep_deg: (90.0, 200.0),
            jitter_m: 0.002,
            jitter_deg: 0.4,
            jumps_per_100: 1.0,
            drop_probability: 0.02,
        }
    }
}

/// An object placed on the table: a target (annotated) or clutter.
#[derive(Debug, Clone)]
struct Placed {
    name: String,
    /// `None` for clutter.
    category: Option<Category>,
    mesh: Mesh,
    /// Tight box side lengths, canonical (diagonal 1).
    extents: Vector3<f32>,
    instance_id: u8,
    target: bool,
    world_from_object: ObjectPose,
}

/// A camera state along the sweep, before jitter.
#[derive(Debug, Clone, Copy)]
struct Waypoint {
    azimuth: f32,
    elevation: f32,
    distance_m: f32,
    look_at: Vector3<f32>,
}

/// A scene being rendered frame by frame. Allocates its buffers once at construction.
pub struct SceneGenerator {
    spec: SceneSpec,
    placed: Vec<Placed>,
    table: Mesh,
    floor: Mesh,
    world_from_table: ObjectPose,
    world_from_floor: ObjectPose,
    /// Camera path: one waypoint per frame slot, and which slots are kept.
    path: Vec<(f64, Waypoint)>,
    next: usize,
    rasterizer: Rasterizer,
    full: DepthBuffer,
    alone: DepthBuffer,
    noise_scratch: NoiseScratch,
    detector: Detector,
}

impl SceneGenerator {
    /// Lay out the scene and plan the camera path.
    ///
    /// # Errors
    /// The noise model or the detector faults are invalid.
    pub fn new(spec: SceneSpec) -> Result<Self, super::WorldError> {
        spec.noise.validate()?;
        let detector = Detector::new(spec.faults)?;
        let mut rng = Rng::derive(spec.seed, &[0x5CE4E]);
        let placed = place_objects(&spec, &mut rng);
        let path = plan_sweep(&spec, &placed, &mut rng);
        let mut spec = spec;
        for m in &mut spec.motions {
            *m = m.resolved(&path);
        }
        let (w, h) = (spec.intrinsics.width, spec.intrinsics.height);
        Ok(SceneGenerator {
            table: box_mesh(Vector3::from(TABLE_SIZE_M)),
            floor: box_mesh(Vector3::new(12.0, 12.0, 0.02)),
            world_from_table: ObjectPose::at(Vector3::new(0.0, 0.0, -TABLE_SIZE_M[2] / 2.0)),
            world_from_floor: ObjectPose::at(Vector3::new(0.0, 0.0, -TABLE_HEIGHT_M - 0.01)),
            placed,
            path,
            next: 0,
            rasterizer: Rasterizer::new(),
            full: DepthBuffer::new(w, h),
            alone: DepthBuffer::new(w, h),
            noise_scratch: NoiseScratch::new(w, h),
            detector,
            spec,
        })
    }

    /// The annotated objects of the scene (the targets), as `dataset.json` lists them.
    /// Distractors are unannotated clutter: background in the masks, as in NOCS-REAL275.
    pub fn objects(&self) -> Vec<SceneObject> {
        self.placed
            .iter()
            .filter_map(|p| {
                Some(SceneObject {
                    instance_id: p.instance_id,
                    category: p.category?,
                    model: p.name.clone(),
                    target: p.target,
                })
            })
            .collect()
    }

    /// Number of frames this generator yields.
    pub fn frame_count(&self) -> u32 {
        self.spec.frames
    }

    /// Render the next frame into `out` (its buffers are reused). Returns `false` when done.
    ///
    /// # Errors
    /// Only on internal size mismatches of the noise model or the detector (a bug).
    pub fn next_frame(&mut self, out: &mut FrameData) -> Result<bool, super::WorldError> {
        let Some(&(timestamp_s, waypoint)) = self.path.get(self.next) else {
            return Ok(false);
        };
        let frame = self.next as u32;
        self.next += 1;
        let mut rng = Rng::derive(self.spec.seed, &[0xF4A3E, frame as u64]);
        let camera_from_world = camera_pose(&waypoint, &self.spec.sweep, &mut rng);
        let k = self.spec.intrinsics;

        self.full.clear();
        let table_pose = compose(&camera_from_world, &self.world_from_table);
        let floor_pose = compose(&camera_from_world, &self.world_from_floor);
        self.rasterizer
            .draw(&mut self.full, &k, &self.table, &table_pose, 0);
        self.rasterizer
            .draw(&mut self.full, &k, &self.floor, &floor_pose, 0);
        // Targets come first in `placed`, in `spec.targets` order; a target out of view is
        // put far below the floor (nothing of it is drawn, its annotation says 0 pixels).
        let homes: Vec<Vector3<f32>> = self
            .placed
            .iter()
            .filter(|p| p.target)
            .map(|p| p.world_from_object.translation_m)
            .collect();
        let poses: Vec<ObjectPose> = self
            .placed
            .iter()
            .enumerate()
            .map(|(i, p)| {
                let mut world_from_object = p.world_from_object;
                if p.target && !self.spec.motions.is_empty() {
                    world_from_object.translation_m =
                        TargetMotion::apply(&self.spec.motions, i, &homes, frame)
                            .unwrap_or(Vector3::new(0.0, 0.0, -100.0));
                }
                compose(&camera_from_world, &world_from_object)
            })
            .collect();
        for (p, pose) in self.placed.iter().zip(&poses) {
            let id = if p.target { p.instance_id as u16 } else { 0 };
            self.rasterizer.draw(&mut self.full, &k, &p.mesh, pose, id);
        }

        out.width = k.width;
        out.height = k.height;
        let n = k.pixel_count();
        out.instance_mask.clear();
        out.instance_mask.extend(
            self.full
                .instance
                .iter()
                .map(|&id| if id == 0 { MASK_BACKGROUND } else { id as u8 }),
        );

        let mut objects = Vec::with_capacity(self.placed.len());
        let mut views = Vec::new();
        for (p, pose) in self.placed.iter().zip(&poses) {
            let Some(category) = p.category.filter(|_| p.target) else {
                continue;
            };
            let visible_px = out
                .instance_mask
                .iter()
                .filter(|&&id| id == p.instance_id)
                .count() as u32;
            let unoccluded_px = if visible_px == 0 {
                0
            } else {
                self.alone.clear();
                self.rasterizer.draw(&mut self.alone, &k, &p.mesh, pose, 1);
                self.alone.instance.iter().filter(|&&id| id != 0).count() as u32
            };
            let visible_fraction = if unoccluded_px == 0 {
                0.0
            } else {
                (visible_px as f32 / unoccluded_px as f32).min(1.0)
            };
            {
                let e = p.extents * pose.size_m;
                objects.push(ObjectAnnotation {
                    instance_id: p.instance_id,
                    category,
                    model: p.name.clone(),
                    pose: *pose,
                    extents_m: [e.x, e.y, e.z],
                    visible_px,
                    visible_fraction,
                });
                views.push(DetectorTarget {
                    instance_id: p.instance_id,
                    category,
                    visible_px,
                    visible_fraction,
                });
            }
        }

        self.spec.noise.apply(
            &mut self.full.depth_m,
            &k,
            &mut rng,
            &mut self.noise_scratch,
        )?;
        out.depth_mm.clear();
        out.depth_mm
            .extend(self.full.depth_m.iter().map(|&z| depth_to_mm(z)));
        debug_assert_eq!(out.depth_mm.len(), n);

        out.detection_mask.clear();
        out.detection_mask.resize(n, MASK_BACKGROUND);
        let detections: Vec<crate::frame::FrameDetection> = self.detector.detect(
            &out.instance_mask,
            k.width,
            k.height,
            &views,
            &mut rng,
            &mut out.detection_mask,
        )?;

        out.annotation = FrameAnnotation {
            frame,
            timestamp_s,
            camera_from_world,
            objects,
            detections,
        };
        Ok(true)
    }
}

/// Metres to the u16 millimetres of a depth PNG (0 stays "no data"; saturates at 65.535 m).
pub fn depth_to_mm(z_m: f32) -> u16 {
    if z_m > 0.0 {
        (z_m * 1000.0).round().clamp(1.0, u16::MAX as f32) as u16
    } else {
        0
    }
}

/// `a ∘ b` for poses whose left factor has size 1 (a rigid camera or world transform).
fn compose(a: &ObjectPose, b: &ObjectPose) -> ObjectPose {
    ObjectPose::new(
        a.rotation * b.rotation,
        a.rotation * b.translation_m + a.translation_m,
        b.size_m,
    )
}

/// Rotation taking the canonical y-up frame to the world z-up frame, then a yaw about world z.
fn upright(yaw: f32) -> UnitQuaternion<f32> {
    let y_to_z = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), FRAC_PI_2);
    UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw) * y_to_z
}

/// Put targets and distractors on the table without overlapping footprints.
fn place_objects(spec: &SceneSpec, rng: &mut Rng) -> Vec<Placed> {
    let mut placed: Vec<Placed> = Vec::new();
    let mut discs: Vec<(f32, f32, f32)> = Vec::new();
    let targets = spec.targets.iter().map(|s| {
        (
            s.name.clone(),
            Some(s.category),
            &s.mesh,
            s.extents(),
            s.size_m,
        )
    });
    let clutter = spec.distractors.iter().map(|d| {
        let extents = d
            .mesh
            .bounds()
            .map_or(Vector3::repeat(0.577), |(lo, hi)| hi - lo);
        (d.name.clone(), None, &d.mesh, extents, d.size_m)
    });
    let mut next_id = 1u8;
    for (name, category, mesh, extents, size_m) in targets.chain(clutter) {
        let target = category.is_some();
        let e = extents * size_m;
        let radius = 0.5 * (e.x * e.x + e.z * e.z).sqrt();
        // Targets near the middle, clutter further out; widen the search if the table is busy.
        let mut spread = if target { 0.18 } else { 0.32 };
        let mut spot = None;
        for attempt in 0..400 {
            if attempt % 100 == 99 {
                spread += 0.05;
            }
            let (x, y) = (rng.range(-spread, spread), rng.range(-spread, spread) * 0.8);
            let free = discs.iter().all(|&(cx, cy, r)| {
                ((x - cx).powi(2) + (y - cy).powi(2)).sqrt() > r + radius + 0.02
            });
            if free {
                spot = Some((x, y));
                break;
            }
        }
        let Some((x, y)) = spot else { continue };
        discs.push((x, y, radius));
        let yaw = rng.range(0.0, TAU);
        placed.push(Placed {
            name,
            category,
            mesh: mesh.clone(),
            extents,
            instance_id: next_id,
            target,
            world_from_object: ObjectPose::new(upright(yaw), Vector3::new(x, y, e.y / 2.0), size_m),
        });
        next_id += 1;
    }
    placed
}

/// A smooth random function on [0, 1]: a sum of a few low-frequency sines, in [-1, 1].
struct Wobble {
    terms: [(f32, f32, f32); 3],
}

impl Wobble {
    fn new(rng: &mut Rng) -> Self {
        let mut terms = [(0.0, 0.0, 0.0); 3];
        for (i, t) in terms.iter_mut().enumerate() {
            *t = (
                rng.range(0.5, 1.0) / (i + 1) as f32,
                rng.range(0.5, 1.5) * (i + 1) as f32,
                rng.range(0.0, TAU),
            );
        }
        Wobble { terms }
    }

    fn at(&self, s: f32) -> f32 {
        let norm: f32 = self.terms.iter().map(|t| t.0).sum();
        self.terms
            .iter()
            .map(|&(a, f, ph)| a * (TAU * f * s + ph).sin())
            .sum::<f32>()
            / norm
    }
}

/// Plan the camera path: one waypoint per kept frame, with timestamps that skip dropped slots.
fn plan_sweep(spec: &SceneSpec, placed: &[Placed], rng: &mut Rng) -> Vec<(f64, Waypoint)> {
    let sw = &spec.sweep;
    let centre = placed
        .iter()
        .filter(|p| p.target)
        .map(|p| p.world_from_object.translation_m)
        .fold(Vector3::zeros(), |a, b| a + b)
        / placed.iter().filter(|p| p.target).count().max(1) as f32;
    let base_distance = rng.range(sw.distance_m.0 + 0.15, sw.distance_m.1 - 0.35);
    let base_elevation = rng.range(sw.elevation_deg.0 + 10.0, sw.elevation_deg.1 - 10.0);
    let start_azimuth = rng.range(0.0, TAU);
    let direction = if rng.chance(0.5) { 1.0 } else { -1.0 };
    let sweep = rng.range(sw.sweep_deg.0, sw.sweep_deg.1).to_radians() * direction;
    let (speed, dist, elev, look_x, look_y) = (
        Wobble::new(rng),
        Wobble::new(rng),
        Wobble::new(rng),
        Wobble::new(rng),
        Wobble::new(rng),
    );
    // Varying speed: the azimuth is the normalised integral of a positive speed profile.
    let slots = spec.frames as usize + spec.frames as usize / 10 + 8;
    let mut progress = Vec::with_capacity(slots);
    let mut acc = 0.0f32;
    for i in 0..slots {
        acc += 1.0 + 0.7 * speed.at(i as f32 / slots as f32);
        progress.push(acc);
    }
    let total = acc.max(1e-6);
    let jump_p = sw.jumps_per_100 / 100.0;
    let (mut jump_az, mut jump_dist) = (0.0f32, 0.0f32);
    let period = 1.0 / spec.rate_hz as f64;
    let mut path = Vec::with_capacity(spec.frames as usize);
    let mut slot = 0usize;
    while path.len() < spec.frames as usize {
        let s = progress[slot.min(slots - 1)] / total;
        if rng.chance(jump_p) {
            jump_az += rng.normal(0.0, 12f32.to_radians());
            jump_dist += rng.normal(0.0, 0.08);
        }
        let keep = !rng.chance(sw.drop_probability);
        if keep {
            let distance_m = (base_distance + 0.25 * dist.at(s) + jump_dist)
                .clamp(sw.distance_m.0, sw.distance_m.1);
            let elevation = (base_elevation + 12.0 * elev.at(s))
                .clamp(sw.elevation_deg.0, sw.elevation_deg.1)
                .to_radians();
            path.push((
                slot as f64 * period,
                Waypoint {
                    azimuth: start_azimuth + sweep * s + jump_az,
                    elevation,
                    distance_m,
                    look_at: centre + Vector3::new(0.04 * look_x.at(s), 0.04 * look_y.at(s), 0.0),
                },
            ));
        }
        slot += 1;
    }
    path
}

/// The camera pose of a waypoint with hand jitter: `camera_from_world`.
fn camera_pose(w: &Waypoint, sweep: &SweepSpec, rng: &mut Rng) -> ObjectPose {
    let (ce, se) = (w.elevation.cos(), w.elevation.sin());
    let eye = w.look_at
        + w.distance_m * Vector3::new(ce * w.azimuth.cos(), ce * w.azimuth.sin(), se)
        + Vector3::new(
            rng.normal(0.0, sweep.jitter_m),
            rng.normal(0.0, sweep.jitter_m),
            rng.normal(0.0, sweep.jitter_m),
        );
    // OpenCV camera: z forward (towards the look-at point), x right, y down (world up is -y).
    let forward = (w.look_at - eye).normalize();
    let right = forward.cross(&Vector3::z()).normalize();
    let down = forward.cross(&right);
    let world_from_camera = Rotation3::from_basis_unchecked(&[right, down, forward]);
    let jitter = UnitQuaternion::from_scaled_axis(Vector3::new(
        rng.normal(0.0, sweep.jitter_deg.to_radians()),
        rng.normal(0.0, sweep.jitter_deg.to_radians()),
        rng.normal(0.0, sweep.jitter_deg.to_radians()),
    ));
    let camera_from_world_r =
        jitter * UnitQuaternion::from_rotation_matrix(&world_from_camera).inverse();
    ObjectPose::new(camera_from_world_r, -(camera_from_world_r * eye), 1.0)
}

/// A closed axis-aligned box mesh centred at the origin with the given side lengths.
pub fn box_mesh(size: Vector3<f32>) -> Mesh {
    let h = size / 2.0;
    let vertices = (0..8)
        .map(|i| {
            Point3::new(
                if i & 1 == 0 { -h.x } else { h.x },
                if i & 2 == 0 { -h.y } else { h.y },
                if i & 4 == 0 { -h.z } else { h.z },
            )
        })
        .collect();
    // Two CCW (seen from outside) triangles per face.
    let quads: [[u32; 4]; 6] = [
        [0, 2, 3, 1], // -z
        [4, 5, 7, 6], // +z
        [0, 1, 5, 4], // -y
        [2, 6, 7, 3], // +y
        [0, 4, 6, 2], // -x
        [1, 3, 7, 5], // +x
    ];
    let triangles = quads
        .iter()
        .flat_map(|q| [[q[0], q[1], q[2]], [q[0], q[2], q[3]]])
        .collect();
    Mesh::new(vertices, triangles)
}

/// The category of each target of a scene spec, for progress messages.
pub fn target_categories(spec: &SceneSpec) -> Vec<Category> {
    spec.targets.iter().map(|s| s.category).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn box_mesh_faces_point_outwards() {
        let m = box_mesh(Vector3::new(1.0, 2.0, 3.0));
        let mut volume = 0.0;
        for t in &m.triangles {
            let [a, b, c] = t.map(|i| m.vertices[i as usize].coords);
            volume += a.dot(&b.cross(&c)) / 6.0;
        }
        assert!((volume - 6.0).abs() < 1e-4, "signed volume {volume}");
    }

    #[test]
    fn upright_maps_canonical_up_to_world_up() {
        let q = upright(0.7);
        let up = q * Vector3::y();
        assert!((up - Vector3::z()).norm() < 1e-6);
    }

    #[test]
    fn camera_looks_at_its_target() {
        let w = Waypoint {
            azimuth: 0.3,
            elevation: 0.6,
            distance_m: 0.8,
            look_at: Vector3::new(0.05, -0.02, 0.0),
        };
        let still = SweepSpec {
            jitter_m: 0.0,
            jitter_deg: 0.0,
            ..SweepSpec::default()
        };
        let pose = camera_pose(&w, &still, &mut Rng::new(1));
        let p = pose.transform_point(&Point3::from(w.look_at));
        assert!(p.x.abs() < 1e-5 && p.y.abs() < 1e-5, "{p:?}");
        assert!((p.z - 0.8).abs() < 1e-5);
        // World up appears as image up (negative camera y).
        let up = pose.rotation * Vector3::z();
        assert!(up.y < 0.0);
    }
}
