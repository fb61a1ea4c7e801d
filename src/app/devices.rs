//! `icaps devices`: the depth cameras this build can open, with their 16-bit depth modes.
//!
//! Lists V4L2 nodes (feature `v4l`, Linux) and OpenNI2 devices (feature `openni`); for a driver
//! that is not built in it says which `--features` to build with, and with nothing attached it
//! says so. Never an error: a listing that fails is reported in the text.

use std::fmt::Write as _;

/// The listing, as printed.
pub fn run() -> String {
    let mut out = String::new();
    v4l_section(&mut out);
    out.push('\n');
    openni_section(&mut out);
    out
}

#[cfg(all(feature = "v4l", target_os = "linux"))]
fn v4l_section(out: &mut String) {
    let devices = crate::source::v4l::list_devices();
    let _ = writeln!(
        out,
        "V4L2 devices (open with --source v4l:PATH or v4l:NAME):"
    );
    if devices.is_empty() {
        let _ = writeln!(out, "  none attached (no /dev/video* node)");
    }
    for d in devices {
        let _ = writeln!(
            out,
            "  {}  {}  (driver {})",
            d.path.display(),
            if d.name.is_empty() {
                "(no name)"
            } else {
                &d.name
            },
            if d.driver.is_empty() { "?" } else { &d.driver }
        );
        if let Some(e) = &d.error {
            let _ = writeln!(out, "    cannot be queried: {e}");
        } else if d.depth_modes.is_empty() {
            let _ = writeln!(out, "    no 16-bit depth mode (Z16, Y16)");
        }
        for m in &d.depth_modes {
            let _ = writeln!(out, "    {m}");
        }
    }
}

#[cfg(not(all(feature = "v4l", target_os = "linux")))]
fn v4l_section(out: &mut String) {
    let _ = writeln!(
        out,
        "V4L2 devices: not built in; {}",
        crate::source::live::NO_V4L
    );
}

#[cfg(feature = "openni")]
fn openni_section(out: &mut String) {
    let _ = writeln!(
        out,
        "OpenNI2 devices (open with --source openni:URI, openni: for the first, openni:FILE.oni):"
    );
    match crate::source::openni::list_devices() {
        Err(e) => {
            let _ = writeln!(out, "  cannot list: {e}");
        }
        Ok(devices) if devices.is_empty() => {
            let _ = writeln!(out, "  none attached");
        }
        Ok(devices) => {
            for d in devices {
                let _ = writeln!(
                    out,
                    "  {}  {} {}  (USB {:04x}:{:04x})",
                    d.uri, d.vendor, d.name, d.usb_vendor_id, d.usb_product_id
                );
                if d.depth_modes.is_empty() {
                    let _ = writeln!(out, "    no depth mode (or it could not be opened)");
                }
                for m in &d.depth_modes {
                    let _ = writeln!(out, "    {m}");
                }
            }
        }
    }
}

#[cfg(not(feature = "openni"))]
fn openni_section(out: &mut String) {
    let _ = writeln!(
        out,
        "OpenNI2 devices: not built in; {}",
        crate::source::live::NO_OPENNI
    );
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_listing_names_both_drivers_and_the_missing_features() {
        let text = run();
        assert!(text.starts_with("V4L2 devices"), "{text}");
        assert!(text.contains("\nOpenNI2 devices"), "{text}");
        #[cfg(not(all(feature = "v4l", target_os = "linux")))]
        assert!(text.contains("--features v4l"), "{text}");
        #[cfg(not(feature = "openni"))]
        assert!(text.contains("--features openni"), "{text}");
        #[cfg(feature = "openni")]
        assert!(!text.contains("cannot list"), "{text}");
    }
}
