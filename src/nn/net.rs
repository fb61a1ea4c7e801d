//! One ONNX network with a fixed input shape, run by tract on the calling thread.
//!
//! The plan (optimised graph) is shared between threads behind an `Arc`; each [`Net`] owns its
//! own execution state, so the tracker can encode on two cores with two `Net`s of one plan
//! ([`Net::fork`]). Input and output are caller-owned `f32` slices; tract allocates its own
//! tensors per call (a constant amount per frame, checked by `tests/alloc_steady_state.rs`).

use super::ModelError;
use super::manifest::NetSpec;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use tract_onnx::prelude::*;

/// A loaded, optimised, shape-checked network.
pub struct Net {
    plan: Arc<TypedRunnableModel>,
    state: TypedSimpleState,
    input_shape: Vec<usize>,
    output_shape: Vec<usize>,
    input_len: usize,
    output_len: usize,
    path: PathBuf,
}

impl std::fmt::Debug for Net {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Net")
            .field("path", &self.path)
            .field("input_shape", &self.input_shape)
            .field("output_shape", &self.output_shape)
            .finish()
    }
}

fn tract_error(path: &Path, e: impl std::fmt::Display) -> ModelError {
    ModelError::Tract {
        path: path.to_path_buf(),
        message: format!("{e:#}"),
    }
}

impl Net {
    /// Load `path` (already hash-checked) with the input shape of `spec`, optimise it, and check
    /// that its output shape is the one `spec` promises.
    ///
    /// # Errors
    /// tract cannot read or optimise the file, or the graph's input count or output shape
    /// differ from the manifest.
    pub fn load(path: &Path, spec: &NetSpec) -> Result<Net, ModelError> {
        let err = |e: TractError| tract_error(path, e);
        // The exporter's value_info carries a symbolic batch; the manifest's fixed shape wins.
        let model = tract_onnx::onnx()
            .with_ignore_value_info(true)
            .model_for_path(path)
            .map_err(err)?;
        if model.inputs.len() != 1 || model.outputs.len() != 1 {
            return Err(ModelError::Shape {
                path: path.to_path_buf(),
                message: format!(
                    "expected one input and one output, the graph has {} and {}",
                    model.inputs.len(),
                    model.outputs.len()
                ),
            });
        }
        let model = model
            .with_input_fact(0, f32::fact(&spec.input_shape).into())
            .map_err(err)?
            .into_optimized()
            .map_err(err)?;
        let out_fact = model.output_fact(0).map_err(err)?;
        let out_shape: Option<Vec<usize>> = out_fact.shape.as_concrete().map(|s| s.to_vec());
        if out_shape.as_deref() != Some(&spec.output_shape[..]) {
            return Err(ModelError::Shape {
                path: path.to_path_buf(),
                message: format!(
                    "the manifest says output {:?} for input {:?}, the graph gives {:?}",
                    spec.output_shape, spec.input_shape, out_fact.shape
                ),
            });
        }
        let plan = model.into_runnable().map_err(err)?;
        let state = plan.spawn().map_err(err)?;
        Ok(Net {
            plan,
            state,
            input_len: spec.input_shape.iter().product(),
            output_len: spec.output_shape.iter().product(),
            input_shape: spec.input_shape.clone(),
            output_shape: spec.output_shape.clone(),
            path: path.to_path_buf(),
        })
    }

    /// Another handle on the same optimised plan with its own state (for another thread).
    ///
    /// # Errors
    /// tract cannot make a new state (it does not for the graphs we ship).
    pub fn fork(&self) -> Result<Net, ModelError> {
        Ok(Net {
            plan: Arc::clone(&self.plan),
            state: self.plan.spawn().map_err(|e| tract_error(&self.path, e))?,
            input_shape: self.input_shape.clone(),
            output_shape: self.output_shape.clone(),
            input_len: self.input_len,
            output_len: self.output_len,
            path: self.path.clone(),
        })
    }

    pub fn input_shape(&self) -> &[usize] {
        &self.input_shape
    }

    pub fn output_shape(&self) -> &[usize] {
        &self.output_shape
    }

    /// Run once: `input` (row-major, the manifest's input shape) into `output`.
    ///
    /// Allocation-free on our side; tract allocates its tensors. Called once per encoder chunk
    /// per frame on the tracker thread.
    ///
    /// # Errors
    /// A buffer of the wrong length, or tract fails (it names the file).
    pub fn run(&mut self, input: &[f32], output: &mut [f32]) -> Result<(), ModelError> {
        if input.len() != self.input_len || output.len() != self.output_len {
            return Err(ModelError::Buffer {
                path: self.path.clone(),
                expected: (self.input_len, self.output_len),
                got: (input.len(), output.len()),
            });
        }
        let tensor =
            Tensor::from_shape(&self.input_shape, input).map_err(|e| tract_error(&self.path, e))?;
        let result = self
            .state
            .run(tvec!(tensor.into_tvalue()))
            .map_err(|e| tract_error(&self.path, e))?;
        let view = result[0]
            .to_plain_array_view::<f32>()
            .map_err(|e| tract_error(&self.path, e))?;
        for (o, v) in output.iter_mut().zip(view.iter()) {
            *o = *v;
        }
        Ok(())
    }
}
