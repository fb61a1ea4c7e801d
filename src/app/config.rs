//! `icaps config check FILE`: load and validate a tracker or camera configuration and print the
//! resolved values (SI units).

use crate::config::{CameraConfig, Config};
use std::path::Path;

/// Load `path` as a camera file when it has a top-level `fx` key (see
/// `firmware_config/cameras/`), else as a tracker configuration, and return the resolved
/// configuration as TOML text.
///
/// # Errors
/// The [`ConfigError`] that names the file and the key (as [`crate::Error::Config`]).
pub fn check(path: &Path) -> crate::Result<String> {
    let text = crate::settings::read(path)?;
    let is_camera = toml::from_str::<toml::Table>(&text).is_ok_and(|t| t.contains_key("fx"));
    let resolved = if is_camera {
        CameraConfig::from_toml(&text, path)?.to_toml()
    } else {
        Config::from_toml(&text, path)?.to_toml()
    };
    resolved.map_err(|e| crate::Error::Usage(format!("{}: {e}", path.display())))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn shipped(rel: &str) -> std::path::PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("firmware_config")
            .join(rel)
    }

    #[test]
    fn checks_tracker_and_camera_files() {
        let tracker = check(&shipped("tracker.toml")).unwrap();
        assert!(
            tracker.contains("[filter]") && tracker.contains("particles = 100"),
            "{tracker}"
        );
        let camera = check(&shipped("cameras/nocs_real275.toml")).unwrap();
        assert!(camera.contains("depth_unit_m = 0.001"), "{camera}");
        assert!(camera.contains("fx = 591.0125"), "{camera}");
    }

    #[test]
    fn a_bad_file_is_an_error_naming_it() {
        let path = std::env::temp_dir().join(format!("icaps-config-{}.toml", std::process::id()));
        let good = std::fs::read_to_string(shipped("cameras/nocs_real275.toml")).unwrap();
        std::fs::write(&path, good.replace("fx = 591.0125", "fx = -1.0")).unwrap();
        let err = check(&path).unwrap_err().to_string();
        std::fs::remove_file(&path).ok();
        assert!(err.contains(&path.display().to_string()), "{err}");
        assert!(err.contains("`fx`"), "{err}");
    }
}
