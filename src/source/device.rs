//! What a live depth camera is asked for, and how it is recovered when frames stop coming
//! (the `[device]` table of `firmware_config/tracker.toml`).

use serde::Serialize;
use std::time::Duration;

/// Live depth cameras (`[device]`): the rate asked for and what to do when frames stop coming.
///
/// A frame not delivered within `timeout_s` is lost (a transient error); after
/// `timeouts_before_reconnect` such losses in a row, or at once when the device reports that it
/// is gone (unplugged), the source closes it and tries to reopen it every `reconnect_interval_s`,
/// up to `reconnect_attempts` times, then fails for good.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct DeviceConfig {
    /// Frame rate asked of the camera, frames per second.
    pub fps: f32,
    /// Longest wait for one frame, seconds.
    pub timeout_s: f32,
    /// Consecutive timeouts after which the device counts as lost.
    pub timeouts_before_reconnect: u32,
    /// Wait between two attempts to reopen a lost device, seconds.
    pub reconnect_interval_s: f32,
    /// Attempts to reopen a lost device before the source fails (0: fail at once).
    pub reconnect_attempts: u32,
    /// Driver buffers (V4L2 mmap buffers).
    pub buffers: u32,
}

impl DeviceConfig {
    /// The frame timeout as a duration.
    pub fn timeout(&self) -> Duration {
        Duration::from_secs_f32(self.timeout_s)
    }

    /// The wait between reconnection attempts as a duration.
    pub fn reconnect_interval(&self) -> Duration {
        Duration::from_secs_f32(self.reconnect_interval_s)
    }
}

impl Default for DeviceConfig {
    /// The shipped `[device]` values (30 fps, 1 s timeout, 3 timeouts, 20 attempts 0.5 s apart,
    /// 4 buffers); a test checks that they are the file's.
    fn default() -> Self {
        DeviceConfig {
            fps: 30.0,
            timeout_s: 1.0,
            timeouts_before_reconnect: 3,
            reconnect_interval_s: 0.5,
            reconnect_attempts: 20,
            buffers: 4,
        }
    }
}
