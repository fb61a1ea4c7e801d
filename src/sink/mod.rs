//! Pose sinks: where the tracker's per-frame output goes. [`PoseSink`] takes one
//! [`PoseReport`] per processed frame on the tracker thread; the implementations write our
//! prediction JSON lines ([`jsonl::JsonlSink`], what `icaps eval` scores), one TUM trajectory
//! per object ([`tum::TumSink`]), keep the reports in memory ([`memory::MemorySink`]), send
//! them to the robot as JSON datagrams ([`udp::UdpSink`]) or as ROS 2 `PoseStamped` topics over
//! Zenoh (`zenoh::ZenohSink`, feature `zenoh`; the wire layout in [`ros2`]). [`spec::SinkSpec`]
//! parses `--sink` values and [`fanout::FanOut`] feeds several sinks.

pub mod bag;
pub mod fanout;
pub mod jsonl;
pub mod memory;
pub mod ros2;
pub mod spec;
pub mod tum;
pub mod udp;
#[cfg(feature = "zenoh")]
pub mod zenoh;

#[cfg(feature = "zenoh")]
pub use self::zenoh::ZenohSink;
pub use bag::BagSink;
pub use fanout::FanOut;
pub use jsonl::JsonlSink;
pub use memory::MemorySink;
pub use spec::{SinkContext, SinkSpec};
pub use tum::TumSink;
pub use udp::UdpSink;

pub use crate::report::{
    FrameFaults, MAX_LATENT_DIM, MAX_TRACKS, PoseReport, StageTimings, TrackState, TrackedObject,
};
use std::path::PathBuf;

/// Why a sink could not write.
#[derive(Debug, thiserror::Error)]
pub enum SinkError {
    /// A file could not be created or written.
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    /// A report cannot be written in the sink's format (e.g. a frame index beyond the format's
    /// range).
    #[error("{path}: frame {frame}: {what}")]
    Unrepresentable {
        path: PathBuf,
        frame: u64,
        what: &'static str,
    },
    /// A network address could not be resolved, or a socket not bound or connected (at
    /// opening; sends that fail while running are counted, not errors).
    #[error("{endpoint}: {source}")]
    Network {
        endpoint: String,
        source: std::io::Error,
    },
    /// A report's datagram would be longer than the sink's bound.
    #[error("{endpoint}: frame {frame}: the datagram would exceed the {max_bytes}-byte bound")]
    Oversize {
        endpoint: String,
        frame: u64,
        max_bytes: usize,
    },
    /// The middleware (Zenoh) could not open a session or declare a publisher, or its thread
    /// failed.
    #[error("{endpoint}: {message}")]
    Middleware { endpoint: String, message: String },
    /// A sink specification (`--sink SPEC`) or a sink option is invalid or names a sink this
    /// build does not have.
    #[error("sink {spec:?}: {why}")]
    Spec { spec: String, why: String },
}

/// A consumer of the tracker's output, called on the tracker thread.
pub trait PoseSink: Send {
    /// Take one frame's report.
    ///
    /// # Errors
    /// A [`SinkError`]; the pipeline stops on the first one.
    fn publish(&mut self, out: &PoseReport) -> Result<(), SinkError>;

    /// The stream has ended: flush and close.
    ///
    /// # Errors
    /// A [`SinkError`] when flushing fails.
    fn finish(&mut self) -> Result<(), SinkError>;

    /// What the user should hear about this sink at the end of a run, one line each (sends
    /// that failed or were dropped: they do not stop a run, so they are said here).
    fn notes(&self, _out: &mut Vec<String>) {}
}
