//! A depth camera's description (`firmware_config/cameras/*.toml`): its intrinsics and the
//! unit of its raw depth values.

use crate::frame::MAX_IMAGE_SIDE_PX;
use crate::geometry::Intrinsics;
use crate::settings::{Checker, ConfigError, parse, read};
use serde::{Deserialize, Serialize};
use std::path::Path;

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct CameraToml {
    fx: f32,
    fy: f32,
    cx: f32,
    cy: f32,
    width_px: u32,
    height_px: u32,
    depth_unit_mm: f32,
}

/// A depth camera (`firmware_config/cameras/*.toml`).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CameraConfig {
    pub intrinsics: Intrinsics,
    /// Metres per unit of the camera's raw depth values.
    pub depth_unit_m: f32,
}

impl CameraConfig {
    /// Read and validate a camera file.
    ///
    /// # Errors
    /// As [`crate::config::Config::load`].
    pub fn load(path: &Path) -> Result<CameraConfig, ConfigError> {
        CameraConfig::from_toml(&read(path)?, path)
    }

    /// Parse and validate camera text; `path` is what errors call the file.
    ///
    /// # Errors
    /// As [`crate::config::Config::load`], less the I/O.
    pub fn from_toml(text: &str, path: &Path) -> Result<CameraConfig, ConfigError> {
        let raw: CameraToml = parse(text, path)?;
        let c = Checker { path };
        let width = c.range("width_px", raw.width_px, 1, MAX_IMAGE_SIDE_PX)?;
        let height = c.range("height_px", raw.height_px, 1, MAX_IMAGE_SIDE_PX)?;
        let fx = c.positive("fx", raw.fx, 1e5)?;
        let fy = c.positive("fy", raw.fy, 1e5)?;
        let cx = c.range("cx", raw.cx, -0.5, width as f32 - 0.5)?;
        let cy = c.range("cy", raw.cy, -0.5, height as f32 - 0.5)?;
        let depth_unit_mm = c.positive("depth_unit_mm", raw.depth_unit_mm, 100.0)?;
        Ok(CameraConfig {
            intrinsics: Intrinsics {
                fx,
                fy,
                cx,
                cy,
                width,
                height,
            },
            depth_unit_m: depth_unit_mm / 1000.0,
        })
    }

    /// The resolved camera as TOML (SI units), for `icaps config check`.
    ///
    /// # Errors
    /// Never for a validated camera.
    pub fn to_toml(&self) -> Result<String, toml::ser::Error> {
        toml::to_string(self)
    }
}
