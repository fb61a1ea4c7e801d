//! The tracker configuration: human-edited TOML in `firmware_config/`, validated into SI values.
//!
//! Two stages:
//! 1. a serde mirror of the file (`#[serde(deny_unknown_fields)]`, units in the key names:
//!    `_mm`, `_deg`, `_ms`, `_px`), so a typo in a key is rejected with the key's name;
//! 2. validation of every range and cross-field rule straight into the parameter structs of the
//!    modules that use them ([`FilterParams`], [`InitParams`], [`ShapeParams`], [`LostParams`],
//!    [`PipelineConfig`], [`DeviceConfig`]), gathered in [`Config`]; SI (metres, radians,
//!    seconds) except counts, pixels and a name that says otherwise.
//!
//! Every error names the file and the key (`filter.particles`), and for parse errors the line.
//! The shipped defaults are `firmware_config/tracker.toml` ([`Config::shipped`]); cameras are
//! `firmware_config/cameras/*.toml` ([`CameraConfig`]).

use crate::Category;
use crate::filter::{FilterParams, RotationMeanParams, ShapePrior};
use crate::pipeline::{DropPolicy, PipelineConfig};
pub use crate::settings::ConfigError;
use crate::settings::{Checker, parse, read};
use crate::shape::refine::RefineConfig;
pub use crate::source::camera::CameraConfig;
pub use crate::source::device::DeviceConfig;
use crate::tracker::init::InitParams;
use crate::tracker::refine::ShapeParams;
use crate::tracker::{LostParams, TrackerParams};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::Path;
use std::str::FromStr;
use std::time::Duration;

/// The most particles a tracker may have (`filter.particles`, and `--particles` on the command
/// line): each carries a crop and a rotation distribution, preallocated at start-up.
pub const MAX_PARTICLES: usize = 10_000;

/// The shipped tracker defaults, compiled in.
pub(crate) const SHIPPED_TRACKER: &str = include_str!("../firmware_config/tracker.toml");

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct TrackerToml {
    seed: u64,
    filter: FilterToml,
    init: InitToml,
    codebook: CodebookToml,
    shape: ShapeToml,
    lost: LostToml,
    budget: BudgetToml,
    pipeline: PipelineToml,
    device: DeviceToml,
    category: BTreeMap<String, CategoryToml>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct FilterToml {
    particles: usize,
    uv_noise_px: f32,
    z_noise_mm: f32,
    size_noise_mm: f32,
    velocity_gain: f32,
    rotation_diffusion: u32,
    likelihood_sigma: f32,
    detection_prior_fraction: f32,
    detection_prior_uv_noise_px: f32,
    centre_box_fraction: f32,
    depth_margin_sizes: f32,
    rotation_top_k: usize,
    rotation_gate_deg: f32,
    rotation_weight_sigma_deg: f32,
    rotation_min_gated_mass: f32,
    posterior_floor: f32,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct InitToml {
    hypotheses: usize,
    steps: u32,
    modes: usize,
    uv_noise_box_fraction: f32,
    size_spread: f32,
    likelihood_sigma: f32,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct CodebookToml {
    grid_level: u32,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct ShapeToml {
    refine_every_frames: u32,
    rounds: u32,
    latentnet: bool,
    points: usize,
    mask_erosion_px: u32,
    extents_resolution: usize,
    lm_iterations: u32,
    refine_size: bool,
    max_shift_sizes: f32,
    max_turn_deg: f32,
    max_size_change: f32,
    min_inlier_fraction: f32,
    anchor_to_mask: bool,
    ramp_keyframes: bool,
    track_iterations: u32,
    track_points: usize,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct LostToml {
    min_similarity: f32,
    frames_to_lose: u32,
    min_box_iou: f32,
    rejected_keyframes: u32,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct BudgetToml {
    frame_ms: f32,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct PipelineToml {
    queue_frames: usize,
    drop_policy: DropPolicy,
    stall_after_ms: u32,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct DeviceToml {
    fps: f32,
    timeout_ms: u32,
    timeouts_before_reconnect: u32,
    reconnect_interval_ms: u32,
    reconnect_attempts: u32,
    buffers: u32,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct CategoryToml {
    size_prior_mm: f32,
    size_min_mm: f32,
    size_max_mm: f32,
    depth_offset_sizes: [f32; 2],
}

// ---------------------------------------------------------------------------------------------
// Stage 2: the validated configuration the code uses.

/// The validated tracker configuration (SI units unless a name says otherwise). Each table is
/// resolved straight into the parameters of the module that uses it; a category's tracker takes
/// them with its size prior ([`TrackerParams::from_config`]).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Config {
    /// Seed of every random generator of the tracker (recorded in outputs for replay).
    pub seed: u64,
    /// The Rao-Blackwellised particle filter (`[filter]`, paper eq. 1–5).
    pub filter: FilterParams,
    /// Initialisation from a detection and its mask (`[init]`, paper §III-B.4).
    pub init: InitParams,
    pub codebook: CodebookConfig,
    /// Shape estimation and pose refinement on keyframes (`[shape]`, paper eq. 6–10).
    pub shape: ShapeParams,
    /// When a track counts as lost (`[lost]`).
    pub lost: LostParams,
    pub budget: BudgetConfig,
    pub pipeline: PipelineConfig,
    pub device: DeviceConfig,
    /// Size priors, one per category in [`Category::ALL`] order.
    pub categories: Vec<CategoryPrior>,
}

/// The rotation codebook (`[codebook]`).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CodebookConfig {
    /// Refinement level of the SO(3) rotation grid.
    pub grid_level: u32,
}

/// The time budget (`[budget]`).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct BudgetConfig {
    /// One frame on the tracker thread, seconds; 0: no budget.
    pub frame_s: f32,
}

impl BudgetConfig {
    /// The frame budget, `None` when disabled.
    pub fn frame(&self) -> Option<Duration> {
        (self.frame_s > 0.0).then(|| Duration::from_secs_f32(self.frame_s))
    }
}

/// A category's size prior (`[category.<name>]`).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CategoryPrior {
    pub category: Category,
    pub size: ShapePrior,
}

impl Config {
    /// Read and validate a tracker configuration file.
    ///
    /// # Errors
    /// [`ConfigError::Io`] when the file cannot be read; [`ConfigError::Parse`] for bad TOML
    /// or an unknown, missing or mistyped key; [`ConfigError::Invalid`] for a value out of
    /// range or inconsistent with another. Every error names the file and the key.
    pub fn load(path: &Path) -> Result<Config, ConfigError> {
        Config::from_toml(&read(path)?, path)
    }

    /// Parse and validate configuration text; `path` is what errors call the file.
    ///
    /// # Errors
    /// As [`Config::load`], less the I/O.
    pub fn from_toml(text: &str, path: &Path) -> Result<Config, ConfigError> {
        let raw: TrackerToml = parse(text, path)?;
        resolve(raw, &Checker { path })
    }

    /// The shipped defaults, `firmware_config/tracker.toml` (compiled in).
    ///
    /// # Errors
    /// Only if the shipped file is broken (a test checks that it is not).
    pub fn shipped() -> Result<Config, ConfigError> {
        Config::from_toml(SHIPPED_TRACKER, Path::new("firmware_config/tracker.toml"))
    }

    /// The size prior of `category`.
    pub fn prior(&self, category: Category) -> ShapePrior {
        // `categories` holds all six in `Category::ALL` order (validation guarantees it).
        self.categories[category.index()].size
    }

    /// The resolved configuration as TOML (SI units), for `icaps config check`.
    ///
    /// # Errors
    /// Never for a validated config (every value is representable in TOML).
    pub fn to_toml(&self) -> Result<String, toml::ser::Error> {
        toml::to_string(self)
    }
}

fn resolve(raw: TrackerToml, c: &Checker<'_>) -> Result<Config, ConfigError> {
    let f = &raw.filter;
    let particles = c.range("filter.particles", f.particles, 1, MAX_PARTICLES)?;
    let gate_deg = c.range("filter.rotation_gate_deg", f.rotation_gate_deg, 0.1, 180.0)?;
    let sigma_deg = c.positive(
        "filter.rotation_weight_sigma_deg",
        f.rotation_weight_sigma_deg,
        180.0,
    )?;
    if sigma_deg > gate_deg {
        return Err(c.invalid(
            "filter.rotation_weight_sigma_deg",
            format!(
                "must not exceed filter.rotation_gate_deg ({gate_deg}): the weighting would be \
                 flat inside the gate, got {sigma_deg}"
            ),
        ));
    }
    let filter = FilterParams {
        particles,
        centre_box_fraction: c.positive(
            "filter.centre_box_fraction",
            f.centre_box_fraction,
            4.0,
        )?,
        depth_margin_sizes: c.range("filter.depth_margin_sizes", f.depth_margin_sizes, 0.0, 1.0)?,
        uv_noise_px: c.range("filter.uv_noise_px", f.uv_noise_px, 0.0, 1000.0)?,
        z_noise_m: c.range("filter.z_noise_mm", f.z_noise_mm, 0.0, 1000.0)? / 1000.0,
        size_noise_m: c.range("filter.size_noise_mm", f.size_noise_mm, 0.0, 1000.0)? / 1000.0,
        velocity_gain: c.range("filter.velocity_gain", f.velocity_gain, 0.0, 1.0)?,
        rotation_diffusion: c.range("filter.rotation_diffusion", f.rotation_diffusion, 0, 10)?
            as usize,
        likelihood_sigma: c.positive("filter.likelihood_sigma", f.likelihood_sigma, 10.0)?,
        detection_prior_fraction: c.range(
            "filter.detection_prior_fraction",
            f.detection_prior_fraction,
            0.0,
            1.0,
        )?,
        detection_prior_uv_noise_px: c.range(
            "filter.detection_prior_uv_noise_px",
            f.detection_prior_uv_noise_px,
            0.0,
            1000.0,
        )?,
        rotation_mean: RotationMeanParams {
            top_k: c.range("filter.rotation_top_k", f.rotation_top_k, 1, 100_000)?,
            gate_rad: gate_deg.to_radians(),
            weight_sigma_rad: sigma_deg.to_radians(),
            min_gated_mass: c.range(
                "filter.rotation_min_gated_mass",
                f.rotation_min_gated_mass,
                0.0,
                1.0,
            )?,
        },
        posterior_floor: c.below_one("filter.posterior_floor", f.posterior_floor)?,
    };

    let i = &raw.init;
    let hypotheses = c.range("init.hypotheses", i.hypotheses, 1, 100_000)?;
    if hypotheses < particles {
        return Err(c.invalid(
            "init.hypotheses",
            format!(
                "must be at least filter.particles ({particles}): the best hypotheses become \
                 the particles, got {hypotheses}"
            ),
        ));
    }
    let init = InitParams {
        hypotheses,
        steps: c.range("init.steps", i.steps, 1, 50)? as usize,
        modes: c.range("init.modes", i.modes, 1, 64)?,
        uv_noise_box_fraction: c.range(
            "init.uv_noise_box_fraction",
            i.uv_noise_box_fraction,
            0.0,
            1.0,
        )?,
        size_spread: c.range("init.size_spread", i.size_spread, 0.0, 4.0)?,
        likelihood_sigma: c.positive("init.likelihood_sigma", i.likelihood_sigma, 10.0)?,
    };

    let codebook = CodebookConfig {
        grid_level: c.range("codebook.grid_level", raw.codebook.grid_level, 0, 6)?,
    };

    let s = &raw.shape;
    let shape = ShapeParams {
        refine_every_frames: c.range(
            "shape.refine_every_frames",
            s.refine_every_frames,
            0,
            10_000,
        )?,
        rounds: c.range("shape.rounds", s.rounds, 1, 20)? as usize,
        use_latentnet: s.latentnet,
        points: c.range("shape.points", s.points, 8, 100_000)?,
        mask_erosion_px: c.range("shape.mask_erosion_px", s.mask_erosion_px, 0, 50)?,
        extents_resolution: c.range("shape.extents_resolution", s.extents_resolution, 4, 128)?,
        refine: RefineConfig {
            iterations: c.range("shape.lm_iterations", s.lm_iterations, 1, 100)? as usize,
            refine_size: s.refine_size,
            ..RefineConfig::default()
        },
        max_shift_sizes: c.positive("shape.max_shift_sizes", s.max_shift_sizes, 10.0)?,
        max_turn_deg: c.positive("shape.max_turn_deg", s.max_turn_deg, 180.0)?,
        max_size_change: c.range("shape.max_size_change", s.max_size_change, 1.0, 10.0)?,
        min_inlier_fraction: c.range(
            "shape.min_inlier_fraction",
            s.min_inlier_fraction,
            0.0,
            1.0,
        )?,
        anchor_to_mask: s.anchor_to_mask,
        ramp_keyframes: s.ramp_keyframes,
        track_iterations: c.range("shape.track_iterations", s.track_iterations, 0, 100)? as usize,
        track_points: c.range("shape.track_points", s.track_points, 30, 10_000)?,
    };

    let l = &raw.lost;
    let lost = LostParams {
        min_similarity: c.range("lost.min_similarity", l.min_similarity, -1.0, 1.0)?,
        frames_to_lose: c.range("lost.frames_to_lose", l.frames_to_lose, 1, 10_000)?,
        min_box_iou: c.range("lost.min_box_iou", l.min_box_iou, 0.0, 1.0)?,
        rejected_keyframes: c.range("lost.rejected_keyframes", l.rejected_keyframes, 0, 10_000)?,
    };

    let frame_ms = c.range("budget.frame_ms", raw.budget.frame_ms, 0.0, 10_000.0)?;
    let budget = BudgetConfig {
        frame_s: frame_ms / 1000.0,
    };

    let pipeline = PipelineConfig {
        queue_frames: c.range("pipeline.queue_frames", raw.pipeline.queue_frames, 1, 64)?,
        frame_budget_ms: frame_ms,
        drop_policy: raw.pipeline.drop_policy,
        stall_after_ms: c.range(
            "pipeline.stall_after_ms",
            raw.pipeline.stall_after_ms,
            0,
            3_600_000,
        )?,
    };

    let d = &raw.device;
    let device = DeviceConfig {
        fps: c.range("device.fps", d.fps, 1.0, 1000.0)?,
        timeout_s: c.range("device.timeout_ms", d.timeout_ms, 1, 60_000)? as f32 / 1000.0,
        timeouts_before_reconnect: c.range(
            "device.timeouts_before_reconnect",
            d.timeouts_before_reconnect,
            1,
            1000,
        )?,
        reconnect_interval_s: c.range(
            "device.reconnect_interval_ms",
            d.reconnect_interval_ms,
            1,
            60_000,
        )? as f32
            / 1000.0,
        reconnect_attempts: c.range(
            "device.reconnect_attempts",
            d.reconnect_attempts,
            0,
            100_000,
        )?,
        buffers: c.range("device.buffers", d.buffers, 2, 32)?,
    };

    let mut priors: [Option<CategoryPrior>; 6] = Default::default();
    for (name, p) in &raw.category {
        let key = |leaf: &str| format!("category.{name}.{leaf}");
        let category = Category::from_str(name)
            .map_err(|e| c.invalid(&format!("category.{name}"), e.to_string()))?;
        let min = c.positive(&key("size_min_mm"), p.size_min_mm, 5000.0)?;
        let max = c.positive(&key("size_max_mm"), p.size_max_mm, 5000.0)?;
        if min > max {
            return Err(c.invalid(
                &key("size_max_mm"),
                format!("must be at least size_min_mm ({min}), got {max}"),
            ));
        }
        let prior = c.range(&key("size_prior_mm"), p.size_prior_mm, min, max)?;
        let [near, far] = p.depth_offset_sizes;
        c.range(&key("depth_offset_sizes"), near, -1.0, 1.0)?;
        c.range(&key("depth_offset_sizes"), far, -1.0, 1.0)?;
        if near >= far {
            return Err(c.invalid(
                &key("depth_offset_sizes"),
                format!("must be [near, far] with near < far, got [{near}, {far}]"),
            ));
        }
        priors[category.index()] = Some(CategoryPrior {
            category,
            size: ShapePrior {
                prior_m: prior / 1000.0,
                min_m: min / 1000.0,
                max_m: max / 1000.0,
                depth_offset_sizes: (near, far),
            },
        });
    }
    let mut categories = Vec::with_capacity(Category::ALL.len());
    for (category, prior) in Category::ALL.into_iter().zip(priors) {
        let prior = prior.ok_or_else(|| {
            c.invalid(
                &format!("category.{category}"),
                "missing: every category needs size_prior_mm, size_min_mm, size_max_mm and \
                 depth_offset_sizes"
                    .to_string(),
            )
        })?;
        categories.push(prior);
    }

    Ok(Config {
        seed: raw.seed,
        filter,
        init,
        codebook,
        shape,
        lost,
        budget,
        pipeline,
        device,
        categories,
    })
}

/// The tracker's parameters come from a configuration (kept here, so the tracker knows nothing
/// of files).
impl TrackerParams {
    /// The parameters for `category` that `config` gives: its tables as resolved, with the
    /// category's `[category.<name>]` size prior.
    pub fn from_config(config: &Config, category: Category) -> TrackerParams {
        TrackerParams {
            filter: config.filter,
            init: config.init,
            lost: config.lost,
            shape: config.shape,
            size: config.prior(category),
            frame_budget_ms: config.budget.frame_s * 1000.0,
            seed: config.seed,
        }
    }

    /// The shipped defaults (`firmware_config/tracker.toml`, compiled in) for `category`, with
    /// the frame budget off (offline use; a live stream sets it from its config).
    ///
    /// # Errors
    /// Only if the shipped file is broken, which `config::tests` rules out.
    pub fn shipped(category: Category) -> Result<TrackerParams, ConfigError> {
        let mut p = TrackerParams::from_config(&Config::shipped()?, category);
        p.frame_budget_ms = 0.0;
        Ok(p)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::Intrinsics;
    use crate::world::shapes::{self, Split};
    use std::path::PathBuf;

    fn shipped_dir() -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("firmware_config")
    }

    #[test]
    fn every_shipped_file_loads() {
        let tracker = Config::load(&shipped_dir().join("tracker.toml")).unwrap();
        assert_eq!(tracker, Config::shipped().unwrap());
        assert_eq!(tracker.filter.particles, 100);
        assert_eq!(tracker.pipeline, PipelineConfig::default());
        assert_eq!(tracker.device, DeviceConfig::default());
        assert_eq!(tracker.device.timeout(), Duration::from_secs(1));
        assert!((tracker.filter.z_noise_m - 0.010).abs() < 1e-7);
        assert!((tracker.filter.rotation_mean.gate_rad - 25f32.to_radians()).abs() < 1e-7);
        assert_eq!(
            tracker.prior(Category::Bowl).depth_offset_sizes,
            (-0.15, 0.2)
        );
        assert!((tracker.budget.frame_s - 0.033).abs() < 1e-7);
        for (prior, c) in tracker.categories.iter().zip(Category::ALL) {
            assert_eq!(prior.category, c);
        }
        let mut cameras = Vec::new();
        for entry in std::fs::read_dir(shipped_dir().join("cameras")).unwrap() {
            let path = entry.unwrap().path();
            if path.extension().is_some_and(|e| e == "toml") {
                let cam = CameraConfig::load(&path).unwrap();
                assert_eq!((cam.intrinsics.width, cam.intrinsics.height), (640, 480));
                let name = path.file_stem().unwrap().to_string_lossy().into_owned();
                // TUM's depth PNGs are 5000 units per metre and the SR300's raw unit is 1/8 mm;
                // every other shipped camera's is 1 mm.
                let unit_mm = if name.contains("sr300") {
                    0.125
                } else if name.starts_with("tum_") {
                    0.2
                } else {
                    1.0
                };
                assert!((cam.depth_unit_m - unit_mm / 1000.0).abs() < 1e-9, "{name}");
                // Every device file says that its values are nominal defaults (the dataset
                // cameras are those the recordings were made with).
                let text = std::fs::read_to_string(&path).unwrap();
                assert!(
                    name == "nocs_real275"
                        || name.starts_with("tum_")
                        || text.contains("DEFAULT, NOT A CALIBRATION"),
                    "{name}"
                );
                cameras.push(name);
            }
        }
        cameras.sort();
        assert_eq!(
            cameras,
            [
                "nocs_real275",
                "orbbec_astra_640x480",
                "primesense_640x480",
                "realsense_d435_640x480",
                "realsense_sr300_640x480",
                "tum_freiburg1",
                "tum_freiburg2",
                "tum_freiburg3",
            ]
        );
        let nocs = CameraConfig::load(&shipped_dir().join("cameras/nocs_real275.toml")).unwrap();
        assert_eq!(nocs.intrinsics, Intrinsics::NOCS_REAL);
    }

    #[test]
    fn resolved_config_prints_and_names_si_keys() {
        let text = Config::shipped().unwrap().to_toml().unwrap();
        for needle in [
            "z_noise_m = 0.01",
            "max_turn_deg = 30",
            "gate_rad = 0.436",
            "drop_policy = \"latest_wins\"",
            "[[categories]]",
        ] {
            assert!(text.contains(needle), "`{needle}` not in\n{text}");
        }
    }

    /// One rejected edit of the shipped file: replace `from` by `to`; the error must name
    /// `key` and contain `message`.
    struct Case {
        from: &'static str,
        to: &'static str,
        key: &'static str,
        message: &'static str,
    }

    const fn case(
        from: &'static str,
        to: &'static str,
        key: &'static str,
        message: &'static str,
    ) -> Case {
        Case {
            from,
            to,
            key,
            message,
        }
    }

    #[test]
    fn every_rejection_names_the_file_and_the_key() {
        let cases = [
            // Stage 1: keys and types.
            case(
                "particles = 100",
                "partcles = 100",
                "filter.partcles",
                "unknown field",
            ),
            case("seed = 1", "seed = 1\nmode = 2", "mode", "unknown field"),
            case("[lost]", "[lots]", "lots", "unknown field"),
            case("particles = 100", "", "filter.particles", "missing field"),
            case(
                "particles = 100",
                "particles = -5",
                "filter.particles",
                "invalid value",
            ),
            case(
                "particles = 100",
                "particles = 1.5",
                "filter.particles",
                "invalid type",
            ),
            case(
                "refine_size = true",
                "refine_size = 1",
                "shape.refine_size",
                "invalid type",
            ),
            case(
                "drop_policy = \"latest_wins\"",
                "drop_policy = \"newest\"",
                "pipeline.drop_policy",
                "unknown variant",
            ),
            case(
                "depth_offset_sizes = [0.0, 0.2]",
                "depth_offset_sizes = [0.05]",
                "category.bottle.depth_offset_sizes",
                "invalid length",
            ),
            case(
                "size_prior_mm = 279",
                "size_prior_m = 0.27",
                "category.bottle.size_prior_m",
                "unknown field",
            ),
            // Stage 2: ranges.
            case(
                "particles = 100",
                "particles = 0",
                "filter.particles",
                "[1, 10000]",
            ),
            case(
                "particles = 100",
                "particles = 20000",
                "filter.particles",
                "got 20000",
            ),
            case(
                "uv_noise_px = 6.0",
                "uv_noise_px = -1.0",
                "filter.uv_noise_px",
                "got -1",
            ),
            case(
                "uv_noise_px = 6.0",
                "uv_noise_px = nan",
                "filter.uv_noise_px",
                "got NaN",
            ),
            case(
                "uv_noise_px = 6.0",
                "uv_noise_px = inf",
                "filter.uv_noise_px",
                "got inf",
            ),
            case(
                "z_noise_mm = 10.0",
                "z_noise_mm = -15.0",
                "filter.z_noise_mm",
                "got -15",
            ),
            case(
                "size_noise_mm = 4.0",
                "size_noise_mm = 1e6",
                "filter.size_noise_mm",
                "[0, 1000]",
            ),
            case(
                "rotation_diffusion = 1",
                "rotation_diffusion = 11",
                "filter.rotation_diffusion",
                "[0, 10]",
            ),
            case(
                "velocity_gain = 0.5",
                "velocity_gain = 1.5",
                "filter.velocity_gain",
                "[0, 1]",
            ),
            case(
                "likelihood_sigma = 0.075",
                "likelihood_sigma = 0.0",
                "filter.likelihood_sigma",
                "(0, 10]",
            ),
            case(
                "detection_prior_fraction = 0.3",
                "detection_prior_fraction = 2.0",
                "filter.detection_prior_fraction",
                "[0, 1]",
            ),
            case(
                "detection_prior_uv_noise_px = 8.0",
                "detection_prior_uv_noise_px = -2.0",
                "filter.detection_prior_uv_noise_px",
                "[0, 1000]",
            ),
            case(
                "rotation_top_k = 200",
                "rotation_top_k = 0",
                "filter.rotation_top_k",
                "[1, 100000]",
            ),
            case(
                "rotation_gate_deg = 25.0",
                "rotation_gate_deg = 270.0",
                "filter.rotation_gate_deg",
                "[0.1, 180]",
            ),
            case(
                "rotation_weight_sigma_deg = 8.0",
                "rotation_weight_sigma_deg = 0.0",
                "filter.rotation_weight_sigma_deg",
                "(0, 180]",
            ),
            case(
                "rotation_min_gated_mass = 0.05",
                "rotation_min_gated_mass = 1.05",
                "filter.rotation_min_gated_mass",
                "[0, 1]",
            ),
            case(
                "posterior_floor = 1e-6",
                "posterior_floor = 1.0",
                "filter.posterior_floor",
                "[0, 1)",
            ),
            case("steps = 3", "steps = 0", "init.steps", "[1, 50]"),
            case("modes = 6", "modes = 65", "init.modes", "[1, 64]"),
            case(
                "uv_noise_box_fraction = 0.15",
                "uv_noise_box_fraction = -0.1",
                "init.uv_noise_box_fraction",
                "[0, 1]",
            ),
            case(
                "size_spread = 0.4",
                "size_spread = 5.0",
                "init.size_spread",
                "[0, 4]",
            ),
            case(
                "likelihood_sigma = 0.1",
                "likelihood_sigma = -0.1",
                "init.likelihood_sigma",
                "(0, 10]",
            ),
            case(
                "grid_level = 2",
                "grid_level = 7",
                "codebook.grid_level",
                "[0, 6]",
            ),
            case(
                "refine_every_frames = 10",
                "refine_every_frames = 10001",
                "shape.refine_every_frames",
                "[0, 10000]",
            ),
            case("rounds = 2", "rounds = 0", "shape.rounds", "[1, 20]"),
            case(
                "lm_iterations = 8",
                "lm_iterations = 101",
                "shape.lm_iterations",
                "[1, 100]",
            ),
            case("points = 400", "points = 4", "shape.points", "[8, 100000]"),
            case(
                "mask_erosion_px = 2",
                "mask_erosion_px = 51",
                "shape.mask_erosion_px",
                "[0, 50]",
            ),
            case(
                "extents_resolution = 12",
                "extents_resolution = 2",
                "shape.extents_resolution",
                "[4, 128]",
            ),
            case(
                "max_shift_sizes = 0.3",
                "max_shift_sizes = 0.0",
                "shape.max_shift_sizes",
                "(0, 10]",
            ),
            case(
                "max_turn_deg = 30.0",
                "max_turn_deg = 200.0",
                "shape.max_turn_deg",
                "(0, 180]",
            ),
            case(
                "max_size_change = 1.5",
                "max_size_change = 0.5",
                "shape.max_size_change",
                "[1, 10]",
            ),
            case(
                "min_inlier_fraction = 0.5",
                "min_inlier_fraction = 1.5",
                "shape.min_inlier_fraction",
                "[0, 1]",
            ),
            case(
                "min_similarity = 0.5",
                "min_similarity = 1.5",
                "lost.min_similarity",
                "[-1, 1]",
            ),
            case(
                "frames_to_lose = 3",
                "frames_to_lose = 0",
                "lost.frames_to_lose",
                "[1, 10000]",
            ),
            case(
                "min_box_iou = 0.1",
                "min_box_iou = -0.2",
                "lost.min_box_iou",
                "[0, 1]",
            ),
            case(
                "frame_ms = 33.0",
                "frame_ms = -1.0",
                "budget.frame_ms",
                "[0, 10000]",
            ),
            case(
                "queue_frames = 3",
                "queue_frames = 0",
                "pipeline.queue_frames",
                "[1, 64]",
            ),
            case(
                "stall_after_ms = 5000",
                "stall_after_ms = 4000000",
                "pipeline.stall_after_ms",
                "[0, 3600000]",
            ),
            case(
                "size_min_mm = 165",
                "size_min_mm = 0",
                "category.bottle.size_min_mm",
                "(0, 5000]",
            ),
            case(
                "size_max_mm = 455",
                "size_max_mm = 9000",
                "category.bottle.size_max_mm",
                "(0, 5000]",
            ),
            case(
                "size_prior_mm = 279",
                "size_prior_mm = 500",
                "category.bottle.size_prior_mm",
                "[165, 455]",
            ),
            // Stage 2: cross-field rules and tables.
            case(
                "hypotheses = 300",
                "hypotheses = 50",
                "init.hypotheses",
                "at least filter.particles (100)",
            ),
            case(
                "depth_offset_sizes = [0.0, 0.2]",
                "depth_offset_sizes = [0.2, 0.0]",
                "category.bottle.depth_offset_sizes",
                "near < far",
            ),
            case(
                "depth_offset_sizes = [0.0, 0.2]",
                "depth_offset_sizes = [0.05, 2.5]",
                "category.bottle.depth_offset_sizes",
                "[-1, 1]",
            ),
            case(
                "rotation_weight_sigma_deg = 8.0",
                "rotation_weight_sigma_deg = 30.0",
                "filter.rotation_weight_sigma_deg",
                "rotation_gate_deg (25)",
            ),
            case(
                "size_max_mm = 455",
                "size_max_mm = 100",
                "category.bottle.size_max_mm",
                "at least size_min_mm (165)",
            ),
            case(
                "timeout_ms = 1000",
                "timeout_msec = 1000",
                "device.timeout_msec",
                "unknown field",
            ),
            case(
                "reconnect_attempts = 20",
                "reconnect_attempts = -1",
                "device.reconnect_attempts",
                "invalid value",
            ),
            case("fps = 30.0", "fps = 0.5", "device.fps", "[1, 1000]"),
            case(
                "timeout_ms = 1000",
                "timeout_ms = 0",
                "device.timeout_ms",
                "[1, 60000]",
            ),
            case(
                "timeouts_before_reconnect = 3",
                "timeouts_before_reconnect = 0",
                "device.timeouts_before_reconnect",
                "[1, 1000]",
            ),
            case(
                "reconnect_interval_ms = 500",
                "reconnect_interval_ms = 70000",
                "device.reconnect_interval_ms",
                "[1, 60000]",
            ),
            case(
                "reconnect_attempts = 20",
                "reconnect_attempts = 100001",
                "device.reconnect_attempts",
                "[0, 100000]",
            ),
            case("buffers = 4", "buffers = 1", "device.buffers", "[2, 32]"),
            case(
                "[category.mug]",
                "[category.cup]",
                "category.cup",
                "unknown category",
            ),
            case(
                "[category.mug]",
                "[category.mugs]",
                "category.mugs",
                "unknown category",
            ),
        ];
        let shipped = SHIPPED_TRACKER;
        let path = Path::new("edited/tracker.toml");
        for (i, c) in cases.iter().enumerate() {
            assert!(
                shipped.contains(c.from),
                "case {i}: `{}` not in the shipped file",
                c.from
            );
            let text = shipped.replacen(c.from, c.to, 1);
            let err = match Config::from_toml(&text, path) {
                Ok(_) => panic!("case {i}: `{}` → `{}` was accepted", c.from, c.to),
                Err(e) => e,
            };
            let msg = err.to_string();
            assert!(msg.starts_with("edited/tracker.toml"), "case {i}: {msg}");
            assert_eq!(err.key(), c.key, "case {i}: {msg}");
            assert!(
                msg.contains(c.message),
                "case {i}: `{msg}` lacks `{}`",
                c.message
            );
        }
    }

    #[test]
    fn a_missing_category_is_named() {
        let start = SHIPPED_TRACKER.find("[category.mug]").unwrap();
        let text = &SHIPPED_TRACKER[..start];
        let err = Config::from_toml(text, Path::new("t.toml")).unwrap_err();
        assert_eq!(err.key(), "category.mug", "{err}");
    }

    #[test]
    fn parse_errors_give_the_line() {
        let text = SHIPPED_TRACKER.replacen("particles = 100", "partcles = 100", 1);
        let line = text
            .lines()
            .position(|l| l.starts_with("partcles"))
            .unwrap()
            + 1;
        match Config::from_toml(&text, Path::new("t.toml")).unwrap_err() {
            ConfigError::Parse { line: l, .. } => assert_eq!(l, line),
            other => panic!("{other}"),
        }
        let broken = "seed = \n";
        let err = Config::from_toml(broken, Path::new("t.toml")).unwrap_err();
        assert!(matches!(err, ConfigError::Parse { line: 1, .. }), "{err}");
        let missing = Config::load(Path::new("/no/such/tracker.toml")).unwrap_err();
        assert!(matches!(missing, ConfigError::Io { .. }));
        assert!(missing.to_string().contains("/no/such/tracker.toml"));
    }

    #[test]
    fn a_typo_in_the_device_table_names_file_line_and_key() {
        let text = SHIPPED_TRACKER.replacen("reconnect_attempts = 20", "reconect_attempts = 20", 1);
        let line = text
            .lines()
            .position(|l| l.starts_with("reconect_attempts"))
            .unwrap()
            + 1;
        let err = Config::from_toml(&text, Path::new("fw/tracker.toml")).unwrap_err();
        assert!(
            matches!(err, ConfigError::Parse { line: l, .. } if l == line),
            "{err}"
        );
        let msg = err.to_string();
        assert!(
            msg.starts_with(&format!(
                "fw/tracker.toml:{line}: key `device.reconect_attempts`"
            )),
            "{msg}"
        );
    }

    #[test]
    fn camera_rejections_name_the_key() {
        let good =
            std::fs::read_to_string(shipped_dir().join("cameras/nocs_real275.toml")).unwrap();
        let cases = [
            case("fx = 591.0125", "fx = 0.0", "fx", "(0, 100000]"),
            case("fy = 590.16775", "fy = -1.0", "fy", "(0, 100000]"),
            case("cx = 322.525", "cx = 700.0", "cx", "[-0.5, 639.5]"),
            case("cy = 244.11084", "cy = -3.0", "cy", "[-0.5, 479.5]"),
            case("width_px = 640", "width_px = 0", "width_px", "[1, 4096]"),
            case(
                "height_px = 480",
                "height_px = 20000",
                "height_px",
                "[1, 4096]",
            ),
            case(
                "depth_unit_mm = 1.0",
                "depth_unit_mm = 0.0",
                "depth_unit_mm",
                "(0, 100]",
            ),
            case(
                "depth_unit_mm = 1.0",
                "depth_unit_m = 0.001",
                "depth_unit_m",
                "unknown field",
            ),
            case("fx = 591.0125", "", "fx", "missing field"),
        ];
        for (i, c) in cases.iter().enumerate() {
            assert!(
                good.contains(c.from),
                "case {i}: `{}` not in the camera file",
                c.from
            );
            let text = good.replacen(c.from, c.to, 1);
            let err = CameraConfig::from_toml(&text, Path::new("cam.toml")).unwrap_err();
            let msg = err.to_string();
            assert!(msg.starts_with("cam.toml"), "case {i}: {msg}");
            assert_eq!(err.key(), c.key, "case {i}: {msg}");
            assert!(
                msg.contains(c.message),
                "case {i}: `{msg}` lacks `{}`",
                c.message
            );
        }
    }

    /// The shipped size priors are the train split's statistics, as `firmware_config/tracker.toml`
    /// says: the prior is the mean of `size_m` over the 120 training instances of each category
    /// (the count `icaps datagen` trains on) to the millimetre, and `[size_min, size_max]` their
    /// range widened to `[0.8 min, 1.2 max]` and rounded outwards to 5 mm.
    #[test]
    fn category_priors_are_the_train_split_statistics() {
        let config = Config::shipped().unwrap();
        let mut measured = String::new();
        let mut ok = true;
        for c in Category::ALL {
            let sizes: Vec<f32> = (0..120)
                .map(|i| shapes::instance(c, Split::Train, i).size_m * 1000.0)
                .collect();
            let mean = sizes.iter().sum::<f32>() / sizes.len() as f32;
            let min = sizes.iter().copied().fold(f32::INFINITY, f32::min);
            let max = sizes.iter().copied().fold(0.0, f32::max);
            let (lo, hi) = (
                (0.8 * min / 5.0).floor() * 5.0,
                (1.2 * max / 5.0).ceil() * 5.0,
            );
            measured += &format!(
                "{c}: mean {mean:.1} mm, range [{min:.1}, {max:.1}] → prior {:.0}, [{lo}, {hi}]\n",
                mean.round()
            );
            let p = config.prior(c);
            ok &= (p.prior_m * 1000.0 - mean.round()).abs() < 0.01
                && (p.min_m * 1000.0 - lo).abs() < 0.01
                && (p.max_m * 1000.0 - hi).abs() < 0.01;
        }
        assert!(
            ok,
            "the shipped priors differ from the measurement:\n{measured}"
        );
    }

    /// `(centre depth − median visible depth) / size` of `mesh` at `size`, seen from elevation
    /// `elevation` (radians) above the table at `yaw` about its up axis, `distance` metres away
    /// (NOCS-REAL275 camera, no noise); `None` when nothing is in view.
    fn depth_offset(
        mesh: &crate::mesh::Mesh,
        size: f32,
        elevation: f32,
        yaw: f32,
        distance: f32,
    ) -> Option<f32> {
        use crate::geometry::ObjectPose;
        use crate::mesh::render::{DepthBuffer, Rasterizer};
        use nalgebra::{Matrix3, Rotation3, UnitQuaternion, Vector3};
        let k = Intrinsics::NOCS_REAL;
        let (c, s) = (elevation.cos(), elevation.sin());
        // The canonical up (y) seen from above: (0, −cos e, −sin e) in the camera frame.
        let look = Rotation3::from_matrix_unchecked(Matrix3::new(
            1.0, 0.0, 0.0, //
            0.0, -c, s, //
            0.0, -s, -c,
        ));
        let rotation = UnitQuaternion::from_rotation_matrix(&look)
            * UnitQuaternion::from_axis_angle(&Vector3::y_axis(), yaw);
        let pose = ObjectPose::new(rotation, Vector3::new(0.0, 0.0, distance), size);
        let mut buf = DepthBuffer::new(k.width, k.height);
        Rasterizer::new().draw(&mut buf, &k, mesh, &pose, 1);
        let mut z: Vec<f32> = buf
            .depth_m
            .iter()
            .zip(&buf.instance)
            .filter(|(_, id)| **id == 1)
            .map(|(z, _)| *z)
            .collect();
        if z.is_empty() {
            return None;
        }
        z.sort_by(f32::total_cmp);
        Some((distance - z[z.len() / 2]) / size)
    }

    /// The shipped `depth_offset_sizes` are the train split's: the 2nd and 98th percentile of
    /// the centre's offset behind the median visible depth over 40 training instances of each
    /// category, 6 random table-top views each, rounded outwards to 0.05.
    #[test]
    fn depth_offsets_are_the_train_split_statistics() {
        let config = Config::shipped().unwrap();
        let mut rng = crate::rng::Rng::new(3);
        let mut measured = String::new();
        let mut ok = true;
        for c in Category::ALL {
            let mut offsets = Vec::new();
            for i in 0..40 {
                let shape = shapes::instance(c, Split::Train, i);
                for _ in 0..6 {
                    let e = rng.range(20f32.to_radians(), 65f32.to_radians());
                    let yaw = rng.range(0.0, std::f32::consts::TAU);
                    offsets.extend(depth_offset(&shape.mesh, shape.size_m, e, yaw, 0.9));
                }
            }
            offsets.sort_by(f32::total_cmp);
            let at = |q: f32| offsets[((offsets.len() - 1) as f32 * q) as usize];
            let (near, far) = (
                (at(0.02) * 20.0).floor() / 20.0,
                (at(0.98) * 20.0).ceil() / 20.0,
            );
            measured += &format!(
                "{c}: p2 {:.3}, p98 {:.3} → depth_offset_sizes = [{near}, {far}]\n",
                at(0.02),
                at(0.98)
            );
            let (n, f) = config.prior(c).depth_offset_sizes;
            ok &= (n - near).abs() < 1e-4 && (f - far).abs() < 1e-4;
        }
        assert!(
            ok,
            "the shipped depth offsets differ from the measurement:\n{measured}"
        );
    }

    #[test]
    fn every_config_key_reaches_the_tracker() {
        let shipped = TrackerParams::shipped(Category::Mug).unwrap();
        assert_eq!(shipped.filter.particles, 100);
        assert_eq!(
            shipped.frame_budget_ms, 0.0,
            "offline defaults carry no budget"
        );
        assert!((shipped.size.prior_m - 0.167).abs() < 1e-6);
        assert!((shipped.size.max_m - 0.240).abs() < 1e-6);
        let text = SHIPPED_TRACKER
            .replacen("particles = 100", "particles = 42", 1)
            .replacen("lm_iterations = 8", "lm_iterations = 3", 1)
            .replacen("max_turn_deg = 30.0", "max_turn_deg = 12.0", 1)
            .replacen("modes = 6", "modes = 2", 1)
            .replacen("frames_to_lose = 3", "frames_to_lose = 4", 1)
            .replacen("frame_ms = 33.0", "frame_ms = 50.0", 1)
            .replacen("seed = 1", "seed = 9", 1);
        let config = Config::from_toml(&text, Path::new("edited.toml")).unwrap();
        let p = TrackerParams::from_config(&config, Category::Bottle);
        assert_eq!(p.filter.particles, 42);
        assert_eq!(p.shape.refine.iterations, 3);
        assert!((p.shape.max_turn_deg - 12.0).abs() < 1e-4);
        assert_eq!(p.init.modes, 2);
        assert_eq!(p.lost.frames_to_lose, 4);
        assert!((p.frame_budget_ms - 50.0).abs() < 1e-3);
        assert_eq!(p.seed, 9);
        assert!((p.size.prior_m - 0.279).abs() < 1e-6);
    }
}
