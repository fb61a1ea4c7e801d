//! The crate's top-level error: one variant per stage, each with a `From` impl.

use std::path::PathBuf;

/// Anything that can go wrong in a command or an API call of this crate.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// Reading, writing or using a mesh failed.
    #[error(transparent)]
    Mesh(#[from] crate::mesh::MeshError),
    /// Writing or reading a dataset failed.
    #[error(transparent)]
    Dataset(#[from] crate::dataset::DatasetError),
    /// A prediction file cannot be read or written.
    #[error(transparent)]
    Prediction(#[from] crate::dataset::prediction::PredictionError),
    /// Shape parameters are out of range.
    #[cfg(feature = "world")]
    #[error(transparent)]
    Shape(#[from] crate::world::shapes::ShapeError),
    /// The sensor noise model's parameters are invalid.
    #[cfg(feature = "world")]
    #[error(transparent)]
    Noise(#[from] crate::world::noise::NoiseError),
    /// The simulated detector's parameters or inputs are invalid.
    #[cfg(feature = "world")]
    #[error(transparent)]
    Detector(#[from] crate::world::detector::DetectorError),
    /// Evaluating predictions failed.
    #[cfg(feature = "world")]
    #[error(transparent)]
    Eval(#[from] crate::eval::EvalError),
    /// A network could not be loaded or run.
    #[error(transparent)]
    Model(#[from] crate::nn::ModelError),
    /// A depth source failed in a way that is not transient (a lost device or recording).
    #[error(transparent)]
    Source(#[from] crate::source::SourceError),
    /// A pose sink could not write.
    #[error(transparent)]
    Sink(#[from] crate::sink::SinkError),
    /// A configuration file was rejected.
    #[error(transparent)]
    Config(#[from] crate::config::ConfigError),
    /// A codebook file is missing, corrupt or stale.
    #[error(transparent)]
    Codebook(#[from] crate::codebook::CodebookError),
    /// An `.npy` array file cannot be read or written.
    #[error(transparent)]
    Npy(#[from] crate::npy::NpyError),
    /// Tracker assembly failed (models, codebook, canonical instance).
    #[error(transparent)]
    Kit(#[from] crate::tracker::kit::KitError),
    /// A picture could not be written.
    #[error(transparent)]
    Viz(#[from] crate::viz::VizError),
    /// The synthetic world could not build a scene or render a frame.
    #[cfg(feature = "world")]
    #[error(transparent)]
    World(#[from] crate::world::WorldError),
    /// A file outside the stages above could not be read or written.
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    /// The caller asked for something that does not exist (unknown suite, bad argument).
    #[error("{0}")]
    Usage(String),
    /// A thread of the real-time pipeline panicked (a bug); the run was stopped cleanly.
    #[error("the {thread} thread stopped on a panic: {message}")]
    Panicked {
        thread: &'static str,
        message: String,
    },
}

/// The crate's result type.
pub type Result<T, E = Error> = std::result::Result<T, E>;

impl From<crate::pipeline::PipelineError> for Error {
    fn from(e: crate::pipeline::PipelineError) -> Self {
        match e {
            crate::pipeline::PipelineError::Source(e) => Error::Source(e),
            crate::pipeline::PipelineError::Sink(e) => Error::Sink(e),
            crate::pipeline::PipelineError::Panicked { thread, message } => {
                Error::Panicked { thread, message }
            }
        }
    }
}
