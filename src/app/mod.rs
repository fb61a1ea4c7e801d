//! The commands behind the `icaps` CLI, as library functions so tests can drive them.
//!
//! `main.rs` only parses arguments and prints errors; every command lives here, one file each.

pub mod bench;
pub mod config;
pub mod datagen;
pub mod demo;
pub mod detect;
pub mod devices;
pub mod eval;
pub mod export;
pub mod gates;
pub mod models;
pub mod oracle;
pub mod progress;
pub mod record;
pub mod stream;
pub mod synth;
pub mod track;
pub mod view;
