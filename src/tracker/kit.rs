//! Assembling trackers: a category's models and codebook loaded once ([`CategoryKit`]), and
//! trackers made from it ([`CategoryKit::tracker`]). Every command and test that tracks builds
//! its trackers here, so they all run the same networks, codebook and buffers.

use super::Tracker;
use super::TrackerParams;
use super::refine::ShapeStage;
use crate::Category;
use crate::codebook::{self, Codebook, CodebookError, CodebookHeader};
use crate::geometry::Intrinsics;
use crate::geometry::rotation_grid::{GridSpec, RotationGrid};
use crate::mesh::Mesh;
use crate::nn::{CategoryModels, CropEncoder, ModelError, Precision};
use crate::shape::sdf_mlp::SdfMlp;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Why a kit or a tracker could not be assembled.
#[derive(Debug, thiserror::Error)]
pub enum KitError {
    /// A network or its manifest does not load.
    #[error(transparent)]
    Model(#[from] ModelError),
    /// A codebook cannot be built, read or written.
    #[error(transparent)]
    Codebook(#[from] CodebookError),
    /// The canonical instance cannot be read.
    #[error(transparent)]
    Mesh(#[from] crate::mesh::MeshError),
    /// The canonical instance file holds no vertices.
    #[error("{path}: the {category} canonical instance has no vertices")]
    EmptyCanonical { path: PathBuf, category: Category },
}

/// Where a kit's models and codebooks come from.
#[derive(Debug, Clone, PartialEq)]
pub struct KitOptions {
    /// Model root (`models/` of the crate by default); each category in `<root>/<category>`.
    pub models: PathBuf,
    pub precision: Precision,
    /// Rotation grid refinement level of the codebook.
    pub grid_level: u32,
    /// Where codebooks are cached.
    pub cache: PathBuf,
}

impl Default for KitOptions {
    /// The shipped models, f32, grid level 2, the default cache folder.
    fn default() -> Self {
        KitOptions {
            models: CategoryModels::shipped_root(),
            precision: Precision::F32,
            grid_level: 2,
            cache: default_cache_dir(),
        }
    }
}

/// `$ICAPS_CACHE`, else `$XDG_CACHE_HOME/icaps`, else `~/.cache/icaps`, else `./.icaps-cache`.
pub fn default_cache_dir() -> PathBuf {
    if let Some(p) = std::env::var_os("ICAPS_CACHE") {
        return PathBuf::from(p);
    }
    if let Some(p) = std::env::var_os("XDG_CACHE_HOME") {
        return PathBuf::from(p).join("icaps");
    }
    if let Some(h) = std::env::var_os("HOME") {
        return PathBuf::from(h).join(".cache").join("icaps");
    }
    PathBuf::from(".icaps-cache")
}

/// The file in a category's model folder that holds its canonical instance, the shape its
/// codebook renders (binary PLY, NOCS canonical frame, box diagonal 1). `icaps models
/// canonical` writes it from the procedural generator; a build without the synthetic world
/// reads it.
pub const CANONICAL_FILE: &str = "canonical.ply";

/// The category's canonical instance and its box extents (diagonal 1): from the procedural
/// generator where the build has the synthetic world, else from [`CANONICAL_FILE`] in the
/// model folder `dir` (a test checks that the two agree).
///
/// # Errors
/// Without the world: the file cannot be read or holds no triangles.
fn canonical(category: Category, dir: &Path) -> Result<(Mesh, [f32; 3]), KitError> {
    #[cfg(feature = "world")]
    {
        let _ = dir;
        let shape = crate::world::shapes::canonical(category);
        let e = shape.extents();
        Ok((shape.mesh, normalised([e.x, e.y, e.z])))
    }
    #[cfg(not(feature = "world"))]
    {
        let path = dir.join(CANONICAL_FILE);
        let mesh = Mesh::read(&path)?;
        let (lo, hi) = mesh
            .bounds()
            .ok_or(KitError::EmptyCanonical { path, category })?;
        let e = hi - lo;
        Ok((mesh, normalised([e.x, e.y, e.z])))
    }
}

/// `e` scaled to a diagonal of 1.
fn normalised(e: [f32; 3]) -> [f32; 3] {
    let norm = (e[0] * e[0] + e[1] * e[1] + e[2] * e[2]).sqrt().max(1e-9);
    e.map(|v| v / norm)
}

/// A category's loaded networks and codebook, ready to make trackers.
#[derive(Debug)]
pub struct CategoryKit {
    pub models: CategoryModels,
    pub codebook: Codebook,
    /// Seconds spent building the codebook (0 when it came from the cache).
    pub codebook_build_s: f32,
    /// Box side lengths of the canonical instance (diagonal 1): the 3D box until a shape is
    /// decoded.
    pub canonical_extents: [f32; 3],
}

impl CategoryKit {
    /// Load a category's models and its codebook: from the cache when it matches the encoder
    /// and grid, else built and cached. `progress(done, total)` is called while a codebook is
    /// built (renders encoded so far, of all).
    ///
    /// # Errors
    /// Model loading fails, or a codebook cannot be built or written.
    pub fn load(
        category: Category,
        opts: &KitOptions,
        mut progress: impl FnMut(usize, usize),
    ) -> Result<CategoryKit, KitError> {
        let dir = CategoryModels::dir_of(&opts.models, category);
        let mut models = CategoryModels::load(&dir, category, opts.precision)?;
        let m = &models.manifest;
        let header = CodebookHeader {
            category,
            encoder_sha256: models.encoder_sha256.clone(),
            grid: GridSpec::level(opts.grid_level),
            count: 0,
            code_dim: m.code_dim,
            crop_px: m.crop_px,
            z0: m.normalisation.z0,
            side_per_size: m.normalisation.side_per_size,
        };
        let path = opts.cache.join(format!(
            "{}-{}-l{}-r{}.codebook",
            category.name(),
            &header.encoder_sha256[..12.min(header.encoder_sha256.len())],
            opts.grid_level,
            codebook::RENDER_VERSION
        ));
        let (canonical_mesh, canonical_extents) = canonical(category, &dir)?;
        match Codebook::load(&path, &header) {
            Ok(codebook) => {
                return Ok(CategoryKit {
                    models,
                    codebook,
                    codebook_build_s: 0.0,
                    canonical_extents,
                });
            }
            Err(CodebookError::Io { .. }) | Err(CodebookError::Stale { .. }) => {}
            Err(e) => eprintln!("{e}; rebuilding it"),
        }
        let start = Instant::now();
        let grid = RotationGrid::new(header.grid);
        let mut header = header;
        header.count = grid.len();
        let total = grid.len();
        let codebook =
            codebook::build(header, grid, &canonical_mesh, &mut models.encoder, |done| {
                progress(done, total)
            })?;
        codebook.save(&path)?;
        // Track with the codes as stored (int8), so a fresh build and a cached codebook give
        // the same poses bit for bit.
        let codebook = Codebook::load(&path, &codebook.header)?;
        Ok(CategoryKit {
            models,
            codebook,
            codebook_build_s: start.elapsed().as_secs_f32(),
            canonical_extents,
        })
    }

    /// Load what a tracker of `category` reads from the model folder `dir`, with the code
    /// [`CategoryKit::load`] and [`CategoryKit::tracker`] use, without building a codebook:
    /// the networks at `precision` against their manifest, the canonical instance, and the SDF
    /// decoder's weights, whose latent size must be LatentNet's (what a shape stage checks).
    /// `icaps models check` runs it, so a folder it passes is one `track` loads. Returns the
    /// loaded networks.
    ///
    /// # Errors
    /// As [`CategoryKit::load`] and [`CategoryKit::tracker`].
    pub fn check_models(
        dir: &Path,
        category: Category,
        precision: Precision,
    ) -> Result<CategoryModels, KitError> {
        let models = CategoryModels::load(dir, category, precision)?;
        canonical(category, dir)?;
        let mlp = decoder(&models)?;
        let (net, sdf) = (models.latentnet.latent_dim(), mlp.latent_dim());
        if net != sdf {
            return Err(ModelError::Shape {
                path: models.sdf_weights.clone(),
                message: format!("LatentNet gives {net} values, the SDF decoder takes {sdf}"),
            }
            .into());
        }
        Ok(models)
    }

    /// The 3D box extents (metres) of an object of box diagonal `size_m` shaped like the
    /// category's canonical instance.
    pub fn extents_m(&self, size_m: f32) -> [f32; 3] {
        self.canonical_extents.map(|e| e * size_m)
    }

    /// A tracker for camera `k` with `threads` encoder threads (1 or 2; other values are
    /// clamped). Every buffer it uses is allocated here.
    ///
    /// # Errors
    /// An encoder or LatentNet cannot be forked, or the SDF decoder's weights do not load.
    pub fn tracker(
        &self,
        k: Intrinsics,
        params: TrackerParams,
        threads: usize,
    ) -> Result<Tracker, KitError> {
        let mut encoders = Vec::with_capacity(threads.clamp(1, 2));
        for _ in 0..threads.clamp(1, 2) {
            encoders.push(Box::new(self.models.encoder.fork()?) as Box<dyn CropEncoder>);
        }
        let shape = if params.shape.refine_every_frames > 0 {
            let mlp = decoder(&self.models)?;
            Some(ShapeStage::new(
                params.shape,
                &k,
                self.models.latentnet.fork()?,
                mlp,
                self.models.manifest.category.is_y_symmetric(),
            )?)
        } else {
            None
        };
        Ok(Tracker::new(
            self.models.manifest.category,
            k,
            params,
            self.codebook.clone(),
            encoders,
            shape,
        ))
    }
}

/// The SDF decoder's weights of `models`, loaded for the refinement.
fn decoder(models: &CategoryModels) -> Result<SdfMlp, ModelError> {
    let path = &models.sdf_weights;
    SdfMlp::load(path).map_err(|e| ModelError::Manifest {
        path: path.clone(),
        message: e.to_string(),
    })
}

#[cfg(all(test, feature = "world"))]
mod tests {
    use super::*;

    /// The canonical instances shipped beside the models are the generator's, so a build
    /// without the synthetic world renders the same codebooks.
    #[test]
    fn the_shipped_canonical_instances_are_the_generators() {
        for category in Category::ALL {
            let dir = CategoryModels::dir_of(&CategoryModels::shipped_root(), category);
            let path = dir.join(CANONICAL_FILE);
            let shipped = Mesh::read(&path).unwrap_or_else(|e| panic!("{e}"));
            let generated = crate::world::shapes::canonical(category);
            assert_eq!(shipped.triangles, generated.mesh.triangles, "{category}");
            assert_eq!(shipped.vertices, generated.mesh.vertices, "{category}");
            let (lo, hi) = shipped.bounds().unwrap();
            let e = hi - lo;
            let from_file = normalised([e.x, e.y, e.z]);
            let (_, from_generator) = canonical(category, &dir).unwrap();
            for (a, b) in from_file.iter().zip(from_generator) {
                assert!(
                    (a - b).abs() < 5e-3,
                    "{category}: {from_file:?} vs {from_generator:?}"
                );
            }
        }
    }
}
