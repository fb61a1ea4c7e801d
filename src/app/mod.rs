//! The commands behind the `icaps` CLI, as library functions so tests can drive them.
//!
//! `main.rs` only parses arguments and prints errors; every command lives here, one file each.

#[cfg(feature = "world")]
pub mod bench;
pub mod config;
#[cfg(feature = "world")]
pub mod datagen;
#[cfg(feature = "world")]
pub mod demo;
pub mod detect;
pub mod devices;
#[cfg(feature = "world")]
pub mod eval;
pub mod export;
#[cfg(feature = "world")]
pub mod gates;
pub mod labels;
pub mod models;
pub mod oracle;
pub mod progress;
pub mod record;
#[cfg(feature = "world")]
pub mod soak;
pub mod source_spec;
pub mod stream;
#[cfg(feature = "world")]
pub mod synth;
pub mod track;
pub mod view;
