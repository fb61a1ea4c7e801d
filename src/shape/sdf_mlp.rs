//! The SDF decoder `f_θ(z, x)` (paper eq. 9) as plain Rust: its weights as training wrote them,
//! and a batched evaluator of the SDF and of its analytic input gradient `∂f/∂x`, which the
//! Gauss-Newton pose refinement needs.
//!
//! # Weight files
//! `models/<category>/sdf_decoder.weights.json` (header) and `.weights.bin` (data), written by
//! `training/icaps_train/sdf_weights.py`, whose module docstring is the format specification and
//! whose `evaluate()` is the reference evaluator: every layer's weight (row-major `[out, in]`,
//! `y = W x + b`) then bias, float32 little-endian, in layer order; the input row is
//! `[latent (L), x, y, z]` in canonical units (NOCS frame, box diagonal 1); layer 0 reads the
//! network input, a skip layer reads `concat(previous, network_input)`; hidden layers are ReLU,
//! the output is linear, a truncated SDF trained against `clamp(sdf, −clamp, clamp)`.
//!
//! # Evaluation
//! The latent is constant during a refinement, so [`SdfEvaluator::set_latent`] folds `W_z z + b`
//! of every layer that reads the network input into a per-latent bias once; per point only the
//! three xyz columns (and the previous activation) are multiplied: 66.4 kMAC a point for the
//! default architecture instead of 82.8 kMAC.
//!
//! Points go through the network in blocks of [`BLOCK`] in a feature-major layout (`[unit][point]`),
//! so each weight is loaded once per block and the inner loops run over contiguous points, which
//! LLVM vectorises. The input gradient is a backward pass (reverse mode) over the same blocks with
//! the transposed weights: one extra product per layer (≈ 1× the forward MACs), where forward mode
//! would carry three tangent columns (≈ 3×). ReLU makes `f` piecewise linear in `x`, so the
//! gradient is exact (the derivative at exactly zero pre-activation is taken as 0, as PyTorch and
//! the reference evaluator do).

use crate::rng::Rng;
use nalgebra::{Point3, Vector3};
use serde::Deserialize;
use sha2::{Digest, Sha256};
use std::path::{Path, PathBuf};

/// The header's `format` value.
pub const FORMAT: &str = "icaps-sdf-mlp";
/// The header version this code reads.
pub const VERSION: u64 = 1;
/// Points per evaluation block: the evaluator's scratch holds one block, so any number of points
/// is evaluated allocation-free; a multiple of the 16-point register tile.
pub const BLOCK: usize = 32;
/// Points per register tile inside a block (two AVX or four SSE/NEON vectors of f32).
const TILE_POINTS: usize = 16;
/// Output rows per register tile. The accumulators are `TILE_ROWS × TILE_POINTS` floats: with
/// AVX2 eight independent 8-wide fused multiply-add chains, enough to cover the FMA latency of
/// two pipes (4 × 8 points left four chains and half the FMA throughput idle: 46 against
/// 84 GFLOP/s, 87 % of the core's measured peak, `benches/README.md`).
const TILE_ROWS: usize = 4;

/// Why a decoder could not be loaded or built.
#[derive(Debug, thiserror::Error)]
pub enum ShapeModelError {
    /// A weight file cannot be read.
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    /// The header does not parse, or names another format, version, dtype or byte order.
    #[error("{path}: {message}")]
    Header { path: PathBuf, message: String },
    /// The data file's float count or SHA-256 differs from the header's, or a layer's offsets
    /// point outside it.
    #[error("{path}: {message}")]
    Data { path: PathBuf, message: String },
    /// The layers do not form a decoder: shapes that do not chain, a bad skip layout, a wrong
    /// activation, non-finite values. `origin` is the header file or "in-memory layers".
    #[error("{origin}: {message}")]
    Layout { origin: String, message: String },
}

/// A latent that does not fit the decoder.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum LatentError {
    /// The latent has `got` values, the decoder takes `expected`.
    #[error("latent of {got} values, the SDF decoder takes {expected}")]
    Length { expected: usize, got: usize },
    /// Value `index` is NaN or infinite.
    #[error("latent value {index} is not finite")]
    NonFinite { index: usize },
}

/// What a dense layer reads.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LayerInput {
    /// The network input `[latent, x, y, z]` (layer 0 only).
    NetworkInput,
    /// The previous layer's output.
    Previous,
    /// `concat(previous output, network input)`, previous first (the skip layer).
    PreviousAndNetworkInput,
}

/// A dense layer's activation.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Activation {
    /// `max(0, y)` (every hidden layer).
    Relu,
    /// The identity (the output layer).
    Linear,
}

/// One dense layer `y = act(W x + b)`.
#[derive(Debug, Clone, PartialEq)]
pub struct DenseLayer {
    /// Row-major `[outputs, inputs]`.
    pub weight: Vec<f32>,
    /// `[outputs]`.
    pub bias: Vec<f32>,
    /// Input width (including the network input's `latent_dim + 3` where the layer reads it).
    pub inputs: usize,
    /// Output width.
    pub outputs: usize,
    /// What the layer reads.
    pub input: LayerInput,
    /// Its activation.
    pub activation: Activation,
}

/// The decoder's weights, checked: layer 0 reads the network input, every later layer the
/// previous output (optionally concatenated with the network input), the shapes chain, hidden
/// layers are ReLU and the last is a linear layer with one output.
#[derive(Debug, Clone, PartialEq)]
pub struct SdfMlp {
    latent_dim: usize,
    clamp: f32,
    layers: Vec<DenseLayer>,
}

/// The JSON header (informational keys such as `input` and `weight_layout` are not read).
#[derive(Deserialize)]
struct Header {
    dtype: String,
    byte_order: String,
    latent_dim: usize,
    clamp: f32,
    data_file: String,
    data_floats: usize,
    data_sha256: String,
    layers: Vec<LayerHeader>,
}

#[derive(Deserialize)]
struct LayerHeader {
    name: String,
    #[serde(rename = "in")]
    inputs: usize,
    #[serde(rename = "out")]
    outputs: usize,
    input: String,
    activation: String,
    weight_offset: usize,
    bias_offset: usize,
}

impl SdfMlp {
    /// Load `sdf_decoder.weights.json` and the data file it names (in the same folder).
    ///
    /// # Errors
    /// [`ShapeModelError`]: a file cannot be read; the header is not `icaps-sdf-mlp` version 1,
    /// float32 little-endian; the data file's float count or SHA-256 differs from the header's;
    /// a layer's offsets leave the data; the layers do not chain (see [`SdfMlp::from_layers`]).
    /// Every message names the file.
    pub fn load(json_path: impl AsRef<Path>) -> Result<SdfMlp, ShapeModelError> {
        let json_path = json_path.as_ref();
        let header_err = |message: String| ShapeModelError::Header {
            path: json_path.to_path_buf(),
            message,
        };
        let text = std::fs::read_to_string(json_path).map_err(|source| ShapeModelError::Io {
            path: json_path.to_path_buf(),
            source,
        })?;
        let value: serde_json::Value =
            serde_json::from_str(&text).map_err(|e| header_err(format!("not JSON: {e}")))?;
        let format = value.get("format").and_then(|v| v.as_str());
        let version = value.get("version").and_then(|v| v.as_u64());
        if format != Some(FORMAT) || version != Some(VERSION) {
            return Err(header_err(format!(
                "not a {FORMAT} v{VERSION} header (format {format:?}, version {version:?})"
            )));
        }
        let header: Header =
            serde_json::from_value(value).map_err(|e| header_err(format!("header: {e}")))?;
        if header.dtype != "float32" || header.byte_order != "little" {
            return Err(header_err(format!(
                "data must be float32 little-endian, the header says {} {}",
                header.dtype, header.byte_order
            )));
        }
        if header.data_file.contains(['/', '\\']) || header.data_file.starts_with('.') {
            return Err(header_err(format!(
                "data_file {:?} must be a plain file name next to the header",
                header.data_file
            )));
        }
        let bin_path = json_path
            .parent()
            .unwrap_or(Path::new(""))
            .join(&header.data_file);
        let bytes = std::fs::read(&bin_path).map_err(|source| ShapeModelError::Io {
            path: bin_path.clone(),
            source,
        })?;
        let data_err = |message: String| ShapeModelError::Data {
            path: bin_path.clone(),
            message,
        };
        if bytes.len() != header.data_floats * 4 {
            return Err(data_err(format!(
                "{} bytes, the header {} says {} floats ({} bytes)",
                bytes.len(),
                json_path.display(),
                header.data_floats,
                header.data_floats * 4
            )));
        }
        let actual: String = Sha256::digest(&bytes)
            .iter()
            .map(|b| format!("{b:02x}"))
            .collect();
        if actual != header.data_sha256.to_ascii_lowercase() {
            return Err(data_err(format!(
                "SHA-256 {actual} does not match the header's {}; the file was changed after \
                 training (retrain, or restore it from git)",
                header.data_sha256
            )));
        }
        let data: Vec<f32> = bytes
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect();
        let mut layers = Vec::with_capacity(header.layers.len());
        for spec in &header.layers {
            let slice = |offset: usize, len: usize, what: &str| {
                data.get(offset..offset + len)
                    .map(<[f32]>::to_vec)
                    .ok_or_else(|| {
                        data_err(format!(
                            "layer {:?}: {what} [{offset}, {}) is outside the {} floats",
                            spec.name,
                            offset + len,
                            data.len()
                        ))
                    })
            };
            let input = match spec.input.as_str() {
                "network_input" => LayerInput::NetworkInput,
                "previous" => LayerInput::Previous,
                "concat(previous, network_input)" => LayerInput::PreviousAndNetworkInput,
                other => {
                    return Err(header_err(format!(
                        "layer {:?}: unknown input {other:?}",
                        spec.name
                    )));
                }
            };
            let activation = match spec.activation.as_str() {
                "relu" => Activation::Relu,
                "none" => Activation::Linear,
                other => {
                    return Err(header_err(format!(
                        "layer {:?}: unknown activation {other:?}",
                        spec.name
                    )));
                }
            };
            layers.push(DenseLayer {
                weight: slice(spec.weight_offset, spec.inputs * spec.outputs, "weight")?,
                bias: slice(spec.bias_offset, spec.outputs, "bias")?,
                inputs: spec.inputs,
                outputs: spec.outputs,
                input,
                activation,
            });
        }
        SdfMlp::build(
            header.latent_dim,
            header.clamp,
            layers,
            &json_path.display().to_string(),
        )
    }

    /// A decoder from layers built in memory (tests, benches, tools).
    ///
    /// # Errors
    /// [`ShapeModelError::Layout`]: no layers; `clamp` not finite and > 0; layer 0 does not read
    /// the network input (`latent_dim + 3` wide); a later layer reads it alone; a layer's input
    /// width differs from the previous output (plus `latent_dim + 3` for a skip layer); weight or
    /// bias lengths differ from the shape; a hidden layer is not ReLU; the last layer is not
    /// linear with one output; a value is not finite.
    pub fn from_layers(
        latent_dim: usize,
        clamp: f32,
        layers: Vec<DenseLayer>,
    ) -> Result<SdfMlp, ShapeModelError> {
        SdfMlp::build(latent_dim, clamp, layers, "in-memory layers")
    }

    fn build(
        latent_dim: usize,
        clamp: f32,
        layers: Vec<DenseLayer>,
        origin: &str,
    ) -> Result<SdfMlp, ShapeModelError> {
        let fail = |message: String| ShapeModelError::Layout {
            origin: origin.to_string(),
            message,
        };
        if !(clamp.is_finite() && clamp > 0.0) {
            return Err(fail(format!("clamp must be finite and > 0, got {clamp}")));
        }
        let network_input = latent_dim + 3;
        let last = layers
            .len()
            .checked_sub(1)
            .ok_or_else(|| fail("no layers".into()))?;
        let mut previous = 0usize;
        for (i, layer) in layers.iter().enumerate() {
            let expected_in = match (i, layer.input) {
                (0, LayerInput::NetworkInput) => network_input,
                (0, other) => {
                    return Err(fail(format!(
                        "layer 0 must read the network input, it reads {other:?}"
                    )));
                }
                (_, LayerInput::NetworkInput) => {
                    return Err(fail(format!(
                        "layer {i} reads the network input alone; only layer 0 may"
                    )));
                }
                (_, LayerInput::Previous) => previous,
                (_, LayerInput::PreviousAndNetworkInput) => previous + network_input,
            };
            if layer.inputs != expected_in {
                return Err(fail(format!(
                    "layer {i} ({:?}) has {} inputs, expected {expected_in}",
                    layer.input, layer.inputs
                )));
            }
            if layer.outputs == 0 {
                return Err(fail(format!("layer {i} has no outputs")));
            }
            if layer.weight.len() != layer.inputs * layer.outputs
                || layer.bias.len() != layer.outputs
            {
                return Err(fail(format!(
                    "layer {i}: weight of {} and bias of {} values for a {}×{} layer",
                    layer.weight.len(),
                    layer.bias.len(),
                    layer.outputs,
                    layer.inputs
                )));
            }
            if let Some(k) = layer
                .weight
                .iter()
                .chain(&layer.bias)
                .position(|v| !v.is_finite())
            {
                return Err(fail(format!("layer {i}: value {k} is not finite")));
            }
            let want = if i == last {
                Activation::Linear
            } else {
                Activation::Relu
            };
            if layer.activation != want {
                return Err(fail(format!(
                    "layer {i} has activation {:?}, expected {want:?}",
                    layer.activation
                )));
            }
            previous = layer.outputs;
        }
        if previous != 1 {
            return Err(fail(format!(
                "the output layer has {previous} outputs, expected 1 (the SDF)"
            )));
        }
        Ok(SdfMlp {
            latent_dim,
            clamp,
            layers,
        })
    }

    /// A decoder of the training architecture (`training/icaps_train/deepsdf.py`: `hidden_layers`
    /// ReLU layers of `width`, the network input concatenated into hidden layer `skip_layer`)
    /// with He-uniform random weights and zero biases: for benches and tests that need the cost
    /// or the algebra of the real architecture, not its shapes.
    ///
    /// # Errors
    /// [`ShapeModelError::Layout`] when `hidden_layers` or `width` is 0, `skip_layer` is 0 or
    /// not below `hidden_layers`, or `clamp` is not finite and > 0.
    pub fn with_random_weights(
        latent_dim: usize,
        width: usize,
        hidden_layers: usize,
        skip_layer: Option<usize>,
        clamp: f32,
        rng: &mut Rng,
    ) -> Result<SdfMlp, ShapeModelError> {
        let fail = |message: String| ShapeModelError::Layout {
            origin: "random layers".into(),
            message,
        };
        if hidden_layers == 0 || width == 0 {
            return Err(fail("need at least one hidden layer of width > 0".into()));
        }
        if let Some(s) = skip_layer
            && !(1..hidden_layers).contains(&s)
        {
            return Err(fail(format!(
                "skip layer {s} must be in 1..{hidden_layers}"
            )));
        }
        let mut layers = Vec::with_capacity(hidden_layers + 1);
        for i in 0..=hidden_layers {
            let (input, inputs) = match i {
                0 => (LayerInput::NetworkInput, latent_dim + 3),
                _ if Some(i) == skip_layer => {
                    (LayerInput::PreviousAndNetworkInput, width + latent_dim + 3)
                }
                _ => (LayerInput::Previous, width),
            };
            let outputs = if i == hidden_layers { 1 } else { width };
            let bound = (6.0 / inputs as f32).sqrt();
            layers.push(DenseLayer {
                weight: (0..inputs * outputs)
                    .map(|_| rng.range(-bound, bound))
                    .collect(),
                bias: vec![0.0; outputs],
                inputs,
                outputs,
                input,
                activation: if i == hidden_layers {
                    Activation::Linear
                } else {
                    Activation::Relu
                },
            });
        }
        SdfMlp::build(latent_dim, clamp, layers, "random layers")
    }

    /// Length of the shape latent `z`.
    pub fn latent_dim(&self) -> usize {
        self.latent_dim
    }

    /// The truncation `δ` the decoder was trained with (canonical units): outputs are meaningful
    /// in `[−δ, δ]` and should be clamped to it.
    pub fn clamp(&self) -> f32 {
        self.clamp
    }

    /// The layers, in order.
    pub fn layers(&self) -> &[DenseLayer] {
        &self.layers
    }
}

/// One layer prepared for evaluation: the latent columns split off, the rest (previous-output
/// columns, then the xyz columns) kept in both orientations.
#[derive(Debug, Clone)]
struct PreparedLayer {
    /// Output rows.
    rows: usize,
    /// Reduced input columns: `prev_cols` previous-output columns, then 3 xyz columns if
    /// `takes_xyz`.
    cols: usize,
    prev_cols: usize,
    takes_xyz: bool,
    relu: bool,
    /// `[rows][cols]` reduced weight.
    weight: Vec<f32>,
    /// `[cols][rows]`, the same transposed (backward pass).
    weight_t: Vec<f32>,
    /// `[rows][latent_dim]` latent columns (empty unless `takes_xyz`).
    weight_latent: Vec<f32>,
    /// The layer's own bias.
    bias: Vec<f32>,
    /// `bias + W_z z` for the current latent (equal to `bias` for layers without network input).
    folded_bias: Vec<f32>,
}

/// Evaluates one decoder for one latent at a time: SDF values and input gradients of any number
/// of points, block by block, allocation-free after [`SdfEvaluator::new`].
#[derive(Debug, Clone)]
pub struct SdfEvaluator {
    latent_dim: usize,
    layers: Vec<PreparedLayer>,
    /// The block's points, feature-major `[3][BLOCK]`.
    xyz: Vec<f32>,
    /// Per layer, its output `[rows + 3][BLOCK]`; the 3 extra rows hold the block's xyz when the
    /// next layer reads the network input, so its input is one contiguous `[cols][BLOCK]` slice.
    acts: Vec<Vec<f32>>,
    /// Backward-pass ping-pong buffers, `[max width + 3][BLOCK]`.
    grad_a: Vec<f32>,
    grad_b: Vec<f32>,
    /// `d sdf / d xyz` of the block, `[3][BLOCK]`.
    grad_xyz: Vec<f32>,
}

impl SdfEvaluator {
    /// Prepare `mlp` for evaluation; the latent starts at zero (call [`SdfEvaluator::set_latent`]).
    /// Scratch holds one block of [`BLOCK`] points, so no point count needs to be known here.
    pub fn new(mlp: &SdfMlp) -> SdfEvaluator {
        let l = mlp.latent_dim;
        let mut layers: Vec<PreparedLayer> = Vec::with_capacity(mlp.layers.len());
        for layer in &mlp.layers {
            let (prev_cols, takes_xyz) = match layer.input {
                LayerInput::NetworkInput => (0, true),
                LayerInput::Previous => (layer.inputs, false),
                LayerInput::PreviousAndNetworkInput => (layer.inputs - l - 3, true),
            };
            let cols = prev_cols + if takes_xyz { 3 } else { 0 };
            let rows = layer.outputs;
            let mut weight = Vec::with_capacity(rows * cols);
            let mut weight_latent = Vec::new();
            for r in 0..rows {
                let row = &layer.weight[r * layer.inputs..(r + 1) * layer.inputs];
                weight.extend_from_slice(&row[..prev_cols]);
                if takes_xyz {
                    weight_latent.extend_from_slice(&row[prev_cols..prev_cols + l]);
                    weight.extend_from_slice(&row[prev_cols + l..]);
                }
            }
            let mut weight_t = vec![0.0; rows * cols];
            for r in 0..rows {
                for c in 0..cols {
                    weight_t[c * rows + r] = weight[r * cols + c];
                }
            }
            layers.push(PreparedLayer {
                rows,
                cols,
                prev_cols,
                takes_xyz,
                relu: layer.activation == Activation::Relu,
                weight,
                weight_t,
                weight_latent,
                bias: layer.bias.clone(),
                folded_bias: layer.bias.clone(),
            });
        }
        let widest = layers.iter().map(|p| p.rows.max(p.cols)).max().unwrap_or(0);
        let acts = layers
            .iter()
            .map(|p| vec![0.0; (p.rows + 3) * BLOCK])
            .collect();
        SdfEvaluator {
            latent_dim: l,
            layers,
            xyz: vec![0.0; 3 * BLOCK],
            acts,
            grad_a: vec![0.0; (widest + 3) * BLOCK],
            grad_b: vec![0.0; (widest + 3) * BLOCK],
            grad_xyz: vec![0.0; 3 * BLOCK],
        }
    }

    /// Use shape latent `z` from now on: folds `W_z z + b` of every layer that reads the network
    /// input into its bias. Allocation-free; called once per refinement round.
    ///
    /// # Errors
    /// [`LatentError`] when `z` has the wrong length or a non-finite value (the latent in use
    /// is then unchanged).
    pub fn set_latent(&mut self, z: &[f32]) -> Result<(), LatentError> {
        if z.len() != self.latent_dim {
            return Err(LatentError::Length {
                expected: self.latent_dim,
                got: z.len(),
            });
        }
        if let Some(index) = z.iter().position(|v| !v.is_finite()) {
            return Err(LatentError::NonFinite { index });
        }
        for layer in self.layers.iter_mut().filter(|p| p.takes_xyz) {
            for (r, b) in layer.folded_bias.iter_mut().enumerate() {
                let w = &layer.weight_latent[r * z.len()..(r + 1) * z.len()];
                *b = layer.bias[r] + w.iter().zip(z).map(|(w, z)| w * z).sum::<f32>();
            }
        }
        Ok(())
    }

    /// Multiply-accumulates per point of one evaluation with the current folding (`with_grad`:
    /// the backward pass too).
    pub fn macs_per_point(&self, with_grad: bool) -> usize {
        let forward: usize = self.layers.iter().map(|p| p.rows * p.cols).sum();
        if with_grad { 2 * forward } else { forward }
    }

    /// Evaluate one block of up to [`BLOCK`] points (the rest of the block is zero-padded).
    fn evaluate_block(
        &mut self,
        points: &[Point3<f32>],
        sdf: &mut [f32],
        grad: Option<&mut [Vector3<f32>]>,
    ) {
        let m = points.len();
        self.xyz.fill(0.0);
        for (j, p) in points.iter().enumerate() {
            for k in 0..3 {
                self.xyz[k * BLOCK + j] = p[k];
            }
        }
        let n = self.layers.len();
        for l in 0..n {
            // The next layer reads the network input: append the xyz rows to this output.
            if self.layers.get(l + 1).is_some_and(|p| p.takes_xyz) {
                let rows = self.layers[l].rows;
                self.acts[l][rows * BLOCK..(rows + 3) * BLOCK].copy_from_slice(&self.xyz);
            }
            let (before, after) = self.acts.split_at_mut(l);
            let input: &[f32] = match before.last() {
                Some(prev) => prev,
                None => &self.xyz,
            };
            let p = &self.layers[l];
            dense_block(
                &p.weight,
                p.rows,
                p.cols,
                Some(&p.folded_bias),
                &input[..p.cols * BLOCK],
                &mut after[0][..p.rows * BLOCK],
                p.relu,
            );
        }
        sdf[..m].copy_from_slice(&self.acts[n - 1][..m]);
        let Some(grad) = grad else { return };

        // Backward: g holds d sdf / d (layer l's output), [rows][BLOCK].
        self.grad_xyz.fill(0.0);
        self.grad_a[..BLOCK].fill(1.0);
        for l in (0..n).rev() {
            let p = &self.layers[l];
            let g = &mut self.grad_a[..p.rows * BLOCK];
            if p.relu {
                for (g, a) in g.iter_mut().zip(&self.acts[l][..p.rows * BLOCK]) {
                    if *a <= 0.0 {
                        *g = 0.0;
                    }
                }
            }
            dense_block(
                &p.weight_t,
                p.cols,
                p.rows,
                None,
                g,
                &mut self.grad_b[..p.cols * BLOCK],
                false,
            );
            if p.takes_xyz {
                let tail = &self.grad_b[p.prev_cols * BLOCK..p.cols * BLOCK];
                for (acc, g) in self.grad_xyz.iter_mut().zip(tail) {
                    *acc += g;
                }
            }
            std::mem::swap(&mut self.grad_a, &mut self.grad_b);
        }
        for (j, g) in grad[..m].iter_mut().enumerate() {
            *g = Vector3::new(
                self.grad_xyz[j],
                self.grad_xyz[BLOCK + j],
                self.grad_xyz[2 * BLOCK + j],
            );
        }
    }
}

impl crate::shape::sdf::Sdf for SdfEvaluator {
    /// The raw network output (not clamped) and its exact input gradient, [`BLOCK`] points at a
    /// time. Allocation-free; called once per refinement iteration on the tracker thread.
    fn evaluate(
        &mut self,
        points: &[Point3<f32>],
        sdf: &mut [f32],
        mut grad: Option<&mut [Vector3<f32>]>,
    ) {
        let sdf = &mut sdf[..points.len()];
        for (b, chunk) in points.chunks(BLOCK).enumerate() {
            let range = b * BLOCK..b * BLOCK + chunk.len();
            let g = grad.as_deref_mut().map(|g| &mut g[range.clone()]);
            self.evaluate_block(chunk, &mut sdf[range], g);
        }
    }
}

/// `out[r][p] = act(bias[r] + Σ_c w[r][c] · input[c][p])` for one block: `w` row-major
/// `[rows][cols]`, `input` `[cols][BLOCK]`, `out` `[rows][BLOCK]`, `act` ReLU or identity.
///
/// On x86-64 CPUs with AVX2 and FMA (checked at run time; the crate's baseline target is
/// SSE2) the same code runs compiled for 8-wide fused multiply-adds; elsewhere
/// plain multiply-then-add (aarch64 fuses too: NEON's `fmla` is baseline there). The fused
/// and unfused sums differ by rounding only (≤ a few ulp per layer).
fn dense_block(
    w: &[f32],
    rows: usize,
    cols: usize,
    bias: Option<&[f32]>,
    input: &[f32],
    out: &mut [f32],
    relu: bool,
) {
    #[cfg(target_arch = "x86_64")]
    if std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma") {
        // SAFETY: the CPU supports AVX2 and FMA, checked just above.
        unsafe { dense_block_avx2_fma(w, rows, cols, bias, input, out, relu) };
        return;
    }
    dense_block_with::<{ cfg!(target_arch = "aarch64") }>(w, rows, cols, bias, input, out, relu);
}

/// [`dense_block_with`] compiled for AVX2 + FMA.
///
/// # Safety
/// The CPU must support AVX2 and FMA.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn dense_block_avx2_fma(
    w: &[f32],
    rows: usize,
    cols: usize,
    bias: Option<&[f32]>,
    input: &[f32],
    out: &mut [f32],
    relu: bool,
) {
    dense_block_with::<true>(w, rows, cols, bias, input, out, relu);
}

/// The body of [`dense_block`]; `FUSED` accumulates with `mul_add` (only where the target
/// has a fused multiply-add instruction, else it is a slow library call).
#[inline(always)]
fn dense_block_with<const FUSED: bool>(
    w: &[f32],
    rows: usize,
    cols: usize,
    bias: Option<&[f32]>,
    input: &[f32],
    out: &mut [f32],
    relu: bool,
) {
    let full = rows - rows % TILE_ROWS;
    for r0 in (0..full).step_by(TILE_ROWS) {
        tile::<TILE_ROWS, FUSED>(w, r0, cols, bias, input, out, relu);
    }
    for r0 in full..rows {
        tile::<1, FUSED>(w, r0, cols, bias, input, out, relu);
    }
}

/// Rows `r0..r0 + R` of [`dense_block`]: register-tiled, `R` rows × `TILE_POINTS` points of
/// accumulators per pass over `cols`.
#[inline(always)]
fn tile<const R: usize, const FUSED: bool>(
    w: &[f32],
    r0: usize,
    cols: usize,
    bias: Option<&[f32]>,
    input: &[f32],
    out: &mut [f32],
    relu: bool,
) {
    let w_rows: [&[f32]; R] = std::array::from_fn(|r| &w[(r0 + r) * cols..(r0 + r + 1) * cols]);
    let b: [f32; R] = std::array::from_fn(|r| bias.map_or(0.0, |b| b[r0 + r]));
    for p0 in (0..BLOCK).step_by(TILE_POINTS) {
        let mut acc = [[0.0f32; TILE_POINTS]; R];
        for r in 0..R {
            acc[r] = [b[r]; TILE_POINTS];
        }
        for c in 0..cols {
            let x: &[f32] = &input[c * BLOCK + p0..c * BLOCK + p0 + TILE_POINTS];
            for r in 0..R {
                let wv = w_rows[r][c];
                for k in 0..TILE_POINTS {
                    acc[r][k] = if FUSED {
                        wv.mul_add(x[k], acc[r][k])
                    } else {
                        acc[r][k] + wv * x[k]
                    };
                }
            }
        }
        for r in 0..R {
            let o = &mut out[(r0 + r) * BLOCK + p0..(r0 + r) * BLOCK + p0 + TILE_POINTS];
            for k in 0..TILE_POINTS {
                o[k] = if relu { acc[r][k].max(0.0) } else { acc[r][k] };
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::shape::sdf::Sdf;

    /// The reference in f64, per point, forward mode, as `sdf_weights.evaluate` does it.
    fn reference(mlp: &SdfMlp, z: &[f32], p: &Point3<f32>) -> (f64, [f64; 3]) {
        let inp: Vec<f64> = z
            .iter()
            .map(|&v| v as f64)
            .chain(p.iter().map(|&v| v as f64))
            .collect();
        let d = inp.len();
        let d_inp: Vec<[f64; 3]> = (0..d)
            .map(|i| {
                let mut t = [0.0; 3];
                if i >= d - 3 {
                    t[i + 3 - d] = 1.0;
                }
                t
            })
            .collect();
        let (mut h, mut dh) = (inp.clone(), d_inp.clone());
        for layer in mlp.layers() {
            match layer.input {
                LayerInput::NetworkInput => (h, dh) = (inp.clone(), d_inp.clone()),
                LayerInput::Previous => {}
                LayerInput::PreviousAndNetworkInput => {
                    h.extend(&inp);
                    dh.extend(&d_inp);
                }
            }
            let mut nh = vec![0.0; layer.outputs];
            let mut ndh = vec![[0.0; 3]; layer.outputs];
            for o in 0..layer.outputs {
                nh[o] = layer.bias[o] as f64;
                for i in 0..layer.inputs {
                    let w = layer.weight[o * layer.inputs + i] as f64;
                    nh[o] += w * h[i];
                    for k in 0..3 {
                        ndh[o][k] += w * dh[i][k];
                    }
                }
                if layer.activation == Activation::Relu && nh[o] <= 0.0 {
                    nh[o] = 0.0;
                    ndh[o] = [0.0; 3];
                }
            }
            (h, dh) = (nh, ndh);
        }
        (h[0], dh[0])
    }

    #[test]
    fn matches_the_reference_on_odd_architectures_and_partial_blocks() {
        let mut rng = Rng::new(7);
        // Width not a multiple of the row tile, skip at 1, odd latent; then no skip at all.
        for (latent, width, hidden, skip) in [(5, 13, 3, Some(1)), (2, 8, 2, None)] {
            let mlp =
                SdfMlp::with_random_weights(latent, width, hidden, skip, 0.1, &mut rng).unwrap();
            let mut eval = SdfEvaluator::new(&mlp);
            let z: Vec<f32> = (0..latent).map(|_| rng.range(-1.0, 1.0)).collect();
            eval.set_latent(&z).unwrap();
            let n = BLOCK + 7; // one full block and a partial one
            let pts: Vec<_> = (0..n)
                .map(|_| {
                    Point3::new(
                        rng.range(-0.5, 0.5),
                        rng.range(-0.5, 0.5),
                        rng.range(-0.5, 0.5),
                    )
                })
                .collect();
            let (mut f, mut g) = (vec![0.0; n], vec![Vector3::zeros(); n]);
            eval.evaluate(&pts, &mut f, Some(&mut g));
            for j in 0..n {
                let (rf, rg) = reference(&mlp, &z, &pts[j]);
                assert!(
                    (f[j] as f64 - rf).abs() < 1e-5,
                    "point {j}: {} vs {rf}",
                    f[j]
                );
                for k in 0..3 {
                    assert!((g[j][k] as f64 - rg[k]).abs() < 1e-5, "point {j} axis {k}");
                }
            }
            // Values alone agree with values and gradients together.
            let mut f2 = vec![0.0; n];
            eval.evaluate(&pts, &mut f2, None);
            assert_eq!(f, f2);
        }
    }

    #[test]
    fn latent_is_checked_and_macs_count_the_folded_layers() {
        let mut rng = Rng::new(3);
        let mlp = SdfMlp::with_random_weights(64, 128, 5, Some(2), 0.1, &mut rng).unwrap();
        let mut eval = SdfEvaluator::new(&mlp);
        assert_eq!(
            eval.set_latent(&[0.0; 3]),
            Err(LatentError::Length {
                expected: 64,
                got: 3
            })
        );
        let mut z = vec![0.0; 64];
        z[9] = f32::NAN;
        assert_eq!(
            eval.set_latent(&z),
            Err(LatentError::NonFinite { index: 9 })
        );
        // deepsdf.py: 82,816 MAC a point, of which 16,384 multiply the latent.
        assert_eq!(eval.macs_per_point(false), 82_816 - 16_384);
        assert_eq!(eval.macs_per_point(true), 2 * (82_816 - 16_384));
    }

    fn fixture(name: &str) -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("tests/fixtures/sdf_smoke")
            .join(name)
    }

    #[test]
    fn golden_outputs_and_gradients_of_the_trained_smoke_decoder() {
        let mlp = SdfMlp::load(fixture("sdf_decoder.weights.json")).unwrap();
        assert_eq!((mlp.latent_dim(), mlp.clamp()), (64, 0.1));
        let input = crate::npy::read_f32(&fixture("golden_sdf_decoder_input.npy")).unwrap();
        let output = crate::npy::read_f32(&fixture("golden_sdf_decoder_output.npy")).unwrap();
        let gradient = crate::npy::read_f32(&fixture("golden_sdf_decoder_gradient.npy")).unwrap();
        assert_eq!(input.shape, vec![1024, 67]);
        assert_eq!(output.shape, vec![1024, 1]);
        assert_eq!(gradient.shape, vec![1024, 3]);
        let mut eval = SdfEvaluator::new(&mlp);
        // Rows are grouped by latent; each run of equal latents is one evaluation.
        let rows: Vec<&[f32]> = input.data.chunks_exact(67).collect();
        let mut start = 0;
        let mut checked = 0;
        while start < rows.len() {
            let z = &rows[start][..64];
            let end = (start..rows.len())
                .find(|&j| &rows[j][..64] != z)
                .unwrap_or(rows.len());
            eval.set_latent(z).unwrap();
            let pts: Vec<_> = rows[start..end]
                .iter()
                .map(|r| Point3::new(r[64], r[65], r[66]))
                .collect();
            let (mut f, mut g) = (vec![0.0; pts.len()], vec![Vector3::zeros(); pts.len()]);
            eval.evaluate(&pts, &mut f, Some(&mut g));
            for (i, j) in (start..end).enumerate() {
                assert!(
                    (f[i] - output.data[j]).abs() < 1e-5,
                    "row {j}: {} vs {}",
                    f[i],
                    output.data[j]
                );
                for (k, &want) in gradient.data[3 * j..3 * j + 3].iter().enumerate() {
                    assert!(
                        (g[i][k] - want).abs() < 1e-5,
                        "row {j} axis {k}: {} vs {want}",
                        g[i][k]
                    );
                }
                checked += 1;
            }
            start = end;
        }
        assert_eq!(checked, 1024);
    }

    #[test]
    fn corrupt_weight_files_are_rejected_naming_the_file() {
        let dir = std::env::temp_dir().join(format!("icaps_sdf_mlp_{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let header = std::fs::read_to_string(fixture("sdf_decoder.weights.json")).unwrap();
        let data = std::fs::read(fixture("sdf_decoder.weights.bin")).unwrap();
        let json = dir.join("sdf_decoder.weights.json");
        let bin = dir.join("sdf_decoder.weights.bin");
        let cases: Vec<(String, Vec<u8>, &str)> = vec![
            (header.clone(), data.clone(), ""),
            (
                header.replace("\"version\": 1", "\"version\": 2"),
                data.clone(),
                "not a icaps-sdf-mlp v1 header",
            ),
            (header.clone(), data[..data.len() - 4].to_vec(), "floats"),
            (
                header.clone(),
                {
                    let mut d = data.clone();
                    d[100] ^= 1;
                    d
                },
                "SHA-256",
            ),
            (
                header.replace("\"in\": 195", "\"in\": 194"),
                data.clone(),
                "layer 2",
            ),
            (
                header.replace("\"float32\"", "\"float16\""),
                data.clone(),
                "float32 little-endian",
            ),
            (
                header.replace("sdf_decoder.weights.bin", "../x.bin"),
                data.clone(),
                "plain file name",
            ),
        ];
        for (h, d, want) in cases {
            std::fs::write(&json, &h).unwrap();
            std::fs::write(&bin, &d).unwrap();
            match SdfMlp::load(&json) {
                Ok(_) => assert!(want.is_empty(), "{want:?} was accepted"),
                Err(e) => {
                    let msg = e.to_string();
                    assert!(
                        !want.is_empty() && msg.contains(want),
                        "{msg:?} should contain {want:?}"
                    );
                    assert!(msg.contains(dir.to_str().unwrap()), "{msg} names no file");
                }
            }
        }
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn layouts_that_do_not_chain_are_rejected() {
        let mut rng = Rng::new(1);
        let good = SdfMlp::with_random_weights(4, 6, 3, Some(2), 0.1, &mut rng).unwrap();
        type Edit = Box<dyn Fn(&mut Vec<DenseLayer>)>;
        let cases: Vec<(Edit, &str)> = vec![
            (
                Box::new(|l| l[1].input = LayerInput::NetworkInput),
                "reads the network input alone",
            ),
            (
                Box::new(|l| l[0].input = LayerInput::Previous),
                "layer 0 must read",
            ),
            (
                Box::new(|l| l[2].input = LayerInput::Previous),
                "has 13 inputs, expected 6",
            ),
            (
                Box::new(|l| l[1].activation = Activation::Linear),
                "expected Relu",
            ),
            (
                Box::new(|l| l[3].activation = Activation::Relu),
                "expected Linear",
            ),
            (
                Box::new(|l| l[1].bias.pop().map(drop).unwrap_or(())),
                "bias of 5 values",
            ),
            (
                Box::new(|l| l[1].weight[3] = f32::INFINITY),
                "value 3 is not finite",
            ),
            (Box::new(|l| l.clear()), "no layers"),
        ];
        for (edit, want) in cases {
            let mut layers = good.layers().to_vec();
            edit(&mut layers);
            let err = SdfMlp::from_layers(4, 0.1, layers).unwrap_err().to_string();
            assert!(err.contains(want), "{err:?} should contain {want:?}");
            assert!(err.starts_with("in-memory layers: "), "{err}");
        }
        let err = SdfMlp::from_layers(4, -1.0, good.layers().to_vec()).unwrap_err();
        assert!(err.to_string().contains("clamp"), "{err}");
    }
}
