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

/// Create the folder a command's output file `out` goes in (nothing for a bare file name).
///
/// # Errors
/// [`crate::Error::Io`] naming the folder.
pub(crate) fn create_parent_dir(out: &std::path::Path) -> crate::Result<()> {
    match out.parent().filter(|p| !p.as_os_str().is_empty()) {
        Some(folder) => std::fs::create_dir_all(folder).map_err(|source| crate::Error::Io {
            path: folder.to_path_buf(),
            source,
        }),
        None => Ok(()),
    }
}
