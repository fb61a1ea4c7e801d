//! A category's networks, loaded from `models/<category>/` against its manifest: the depth
//! encoder (f32 or int8), LatentNet, and the paths of the SDF decoder's raw weights.

use super::ModelError;
use super::manifest::{Manifest, NetSpec, verified_path};
use super::net::Net;
use crate::Category;
use std::path::{Path, PathBuf};

/// Which encoder file to run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Precision {
    /// The float32 encoder.
    #[default]
    F32,
    /// The QLinearConv/QLinearMatMul int8 encoder (real integer kernels in tract).
    Int8,
}

/// The depth encoder: normalised `crop_px²` crops in, `code_dim` codes out, run in chunks of
/// the exported batch size (the last chunk padded).
#[derive(Debug)]
pub struct Encoder {
    net: Net,
    chunk: usize,
    crop_len: usize,
    code_dim: usize,
    staging_in: Vec<f32>,
    staging_out: Vec<f32>,
}

impl Encoder {
    fn new(net: Net) -> Result<Encoder, ModelError> {
        let (i, o) = (net.input_shape(), net.output_shape());
        let chunk = i[0];
        if i.len() != 4 || i[1] != 1 || i[2] != i[3] || o.len() != 2 || o[0] != chunk {
            return Err(ModelError::Shape {
                path: PathBuf::from("encoder"),
                message: format!("expected [B, 1, P, P] -> [B, C], got {i:?} -> {o:?}"),
            });
        }
        let crop_len = i[2] * i[3];
        let code_dim = o[1];
        Ok(Encoder {
            chunk,
            crop_len,
            code_dim,
            staging_in: vec![0.0; chunk * crop_len],
            staging_out: vec![0.0; chunk * code_dim],
            net,
        })
    }

    /// Crops per network call.
    pub fn chunk(&self) -> usize {
        self.chunk
    }

    /// Values per crop (`crop_px²`).
    pub fn crop_len(&self) -> usize {
        self.crop_len
    }

    /// Code length.
    pub fn code_dim(&self) -> usize {
        self.code_dim
    }

    /// Another encoder on the same plan with its own state and buffers (for another thread).
    ///
    /// # Errors
    /// See [`Net::fork`].
    pub fn fork(&self) -> Result<Encoder, ModelError> {
        Encoder::new(self.net.fork()?)
    }

    /// Encode `crops.len() / crop_len` crops into `codes` (`code_dim` each).
    ///
    /// Allocation-free on our side; called once per frame on the tracker thread.
    ///
    /// # Errors
    /// `crops` is not whole crops, `codes` is the wrong length, or tract fails.
    pub fn encode(&mut self, crops: &[f32], codes: &mut [f32]) -> Result<(), ModelError> {
        let n = crops.len() / self.crop_len;
        if n * self.crop_len != crops.len() || codes.len() != n * self.code_dim {
            return Err(ModelError::Buffer {
                path: PathBuf::from("encoder"),
                expected: (n * self.crop_len, n * self.code_dim),
                got: (crops.len(), codes.len()),
            });
        }
        for (c_in, c_out) in crops
            .chunks(self.chunk * self.crop_len)
            .zip(codes.chunks_mut(self.chunk * self.code_dim))
        {
            if c_in.len() == self.staging_in.len() {
                self.net.run(c_in, c_out)?;
            } else {
                // The last, short chunk: pad with zeros and keep only the real codes.
                self.staging_in[..c_in.len()].copy_from_slice(c_in);
                self.staging_in[c_in.len()..].fill(0.0);
                self.net.run(&self.staging_in, &mut self.staging_out)?;
                c_out.copy_from_slice(&self.staging_out[..c_out.len()]);
            }
        }
        Ok(())
    }
}

impl super::CropEncoder for Encoder {
    fn chunk(&self) -> usize {
        self.chunk
    }

    fn crop_len(&self) -> usize {
        self.crop_len
    }

    fn code_dim(&self) -> usize {
        self.code_dim
    }

    fn encode(&mut self, crops: &[f32], codes: &mut [f32]) -> Result<(), ModelError> {
        Encoder::encode(self, crops, codes)
    }
}

/// LatentNet: `points × 3` object-frame points (divided by the size) in, a shape latent out.
#[derive(Debug)]
pub struct LatentNet {
    net: Net,
    points: usize,
    latent_dim: usize,
}

impl LatentNet {
    /// Another LatentNet on the same plan with its own state (for another tracker).
    ///
    /// # Errors
    /// See [`Net::fork`].
    pub fn fork(&self) -> Result<LatentNet, ModelError> {
        Ok(LatentNet {
            net: self.net.fork()?,
            points: self.points,
            latent_dim: self.latent_dim,
        })
    }

    /// Points per call.
    pub fn points(&self) -> usize {
        self.points
    }

    /// Latent length.
    pub fn latent_dim(&self) -> usize {
        self.latent_dim
    }

    /// Predict the latent of `points` (`points() × 3` values, x, y, z rows) into `latent`.
    ///
    /// Allocation-free on our side; called once per refinement round on keyframes.
    ///
    /// # Errors
    /// Wrong buffer lengths or a tract failure.
    pub fn predict(&mut self, points: &[f32], latent: &mut [f32]) -> Result<(), ModelError> {
        self.net.run(points, latent)
    }
}

/// Everything a tracker of one category loads from `models/<category>/`.
#[derive(Debug)]
pub struct CategoryModels {
    pub dir: PathBuf,
    pub manifest: Manifest,
    pub encoder: Encoder,
    pub latentnet: LatentNet,
    /// The SDF decoder's raw weights (header JSON), hash-checked with its data file.
    pub sdf_weights: PathBuf,
    /// SHA-256 of the encoder file in use (the codebook is tied to it).
    pub encoder_sha256: String,
}

fn load_net(dir: &Path, spec: &NetSpec) -> Result<Net, ModelError> {
    let path = verified_path(dir, &spec.file, &spec.sha256)?;
    Net::load(&path, spec)
}

/// The environment variable that names the model root (`--models` still wins).
pub const MODELS_ENV: &str = "ICAPS_MODELS";

/// Whether `dir` looks like a model root: a category folder with a manifest.
fn is_model_root(dir: &Path) -> bool {
    Category::ALL
        .iter()
        .any(|c| dir.join(c.name()).join("manifest.toml").is_file())
}

impl CategoryModels {
    /// The model directory of `category` under `root` (`models/` of this crate by default).
    pub fn dir_of(root: &Path, category: Category) -> PathBuf {
        root.join(category.name())
    }

    /// Where the shipped models are looked for when no `--models` is given, first found wins:
    /// `$ICAPS_MODELS`; a `models/` folder beside the executable or in one of its four parent
    /// folders (an unpacked release, `target/release/` of a checkout), or
    /// `share/icaps/models` under the executable's prefix (`/usr/local/bin/icaps` →
    /// `/usr/local/share/icaps/models`); else `models` of the working directory. Never a path
    /// fixed when the binary was built: a deployed binary finds the models deployed with it.
    pub fn shipped_root() -> PathBuf {
        if let Some(dir) = std::env::var_os(MODELS_ENV).filter(|d| !d.is_empty()) {
            return PathBuf::from(dir);
        }
        let exe = std::env::current_exe().ok();
        let found = exe.as_deref().and_then(|exe| {
            let mut candidates = exe
                .ancestors()
                .skip(1)
                .take(5)
                .map(|dir| dir.join("models"))
                .collect::<Vec<_>>();
            if let Some(prefix) = exe.parent().and_then(Path::parent) {
                candidates.push(prefix.join("share/icaps/models"));
            }
            candidates.into_iter().find(|d| is_model_root(d))
        });
        found.unwrap_or_else(|| PathBuf::from("models"))
    }

    /// Load and check a category's networks from `dir`.
    ///
    /// # Errors
    /// A missing or malformed manifest, a file whose hash differs from the manifest, a graph
    /// whose shapes differ from it, or an int8 request where no int8 encoder is shipped.
    pub fn load(
        dir: &Path,
        category: Category,
        precision: Precision,
    ) -> Result<CategoryModels, ModelError> {
        let manifest = Manifest::load(dir, category)?;
        let spec = match precision {
            Precision::F32 => &manifest.nets.encoder,
            Precision::Int8 => {
                manifest
                    .nets
                    .encoder_int8
                    .as_ref()
                    .ok_or_else(|| ModelError::Manifest {
                        path: dir.join("manifest.toml"),
                        message: "no [nets.encoder_int8] entry: this model has no int8 encoder"
                            .into(),
                    })?
            }
        };
        let check_dims = |what: &str, ok: bool| {
            if ok {
                Ok(())
            } else {
                Err(ModelError::Shape {
                    path: dir.join("manifest.toml"),
                    message: format!("{what} disagrees with the manifest's sizes"),
                })
            }
        };
        check_dims(
            "nets.encoder input/output",
            spec.input_shape.get(2) == Some(&manifest.crop_px)
                && spec.output_shape.get(1) == Some(&manifest.code_dim),
        )?;
        check_dims(
            "nets.latentnet output",
            manifest.nets.latentnet.output_shape.last() == Some(&manifest.latent_dim),
        )?;
        let encoder = Encoder::new(load_net(dir, spec)?)?;
        let ln_spec = &manifest.nets.latentnet;
        let latentnet = LatentNet {
            net: load_net(dir, ln_spec)?,
            points: ln_spec.input_shape.get(1).copied().unwrap_or(0),
            latent_dim: manifest.latent_dim,
        };
        let w = &manifest.nets.sdf_decoder_weights;
        let sdf_weights = verified_path(dir, &w.file, &w.sha256)?;
        verified_path(dir, &w.data_file, &w.data_sha256)?;
        Ok(CategoryModels {
            dir: dir.to_path_buf(),
            encoder_sha256: spec.sha256.clone(),
            manifest,
            encoder,
            latentnet,
            sdf_weights,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_shipped_models_are_found_from_the_executable_not_the_build() {
        // This test binary lives in target/<profile>/deps of the checkout: the checkout's
        // models/ is among its parents' (unless ICAPS_MODELS names another root).
        let root = CategoryModels::shipped_root();
        assert!(is_model_root(&root), "{}", root.display());
        if std::env::var_os(MODELS_ENV).is_none() {
            let exe = std::env::current_exe().unwrap();
            assert!(
                exe.ancestors().any(|a| a.join("models") == root),
                "{} is not beside {}",
                root.display(),
                exe.display()
            );
        }
        let empty = std::env::temp_dir().join(format!("icaps-no-models-{}", std::process::id()));
        std::fs::create_dir_all(empty.join("mug")).unwrap();
        assert!(!is_model_root(&empty), "a folder without manifests");
        std::fs::remove_dir_all(&empty).ok();
    }
}
