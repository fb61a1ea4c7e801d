//! `icaps detect`: the tabletop detector on one frame of a dataset, as a picture and a list.
//!
//! The picture has two panels over the depth image: the plane inliers (green) and the pixels
//! below the plane (blue) on the left; the proposals' masks, boxes and indices on the right.

use crate::Error;
use crate::dataset::Dataset;
use crate::detect::{Outcome, PixelClass, TabletopDetector, TabletopParams};
use crate::geometry::Intrinsics;
use crate::viz::Canvas;
use crate::viz::overlay::{depth_canvas, draw_mask};
use std::fmt::Write as _;
use std::path::Path;

/// Options of `icaps detect`.
#[derive(Debug, Clone)]
pub struct DetectOptions {
    /// Scene folder name, e.g. `scene_1`.
    pub scene: String,
    pub frame: u32,
    pub params: TabletopParams,
}

/// The picture of the detector's last frame (see the module docs): two panels and a caption.
pub fn picture(
    depth_mm: &[u16],
    k: &Intrinsics,
    detector: &TabletopDetector,
    caption: &str,
) -> Canvas {
    let (w, h) = (k.width, k.height);
    let mut left = depth_canvas(w, h, depth_mm);
    let mut right = left.clone();
    for (i, class) in detector.pixel_classes().iter().enumerate() {
        let (x, y) = ((i % w as usize) as i64, (i / w as usize) as i64);
        match class {
            PixelClass::Plane => left.blend(x, y, [40, 230, 60], 0.45),
            PixelClass::Below => left.blend(x, y, [40, 80, 255], 0.45),
            _ => {}
        }
    }
    draw_mask(&mut right, detector.proposal_mask(), 0.4);
    for (i, p) in detector.proposals().iter().enumerate() {
        let [x0, y0, x1, y1] = p.box_px;
        right.rect(x0, y0, x1, y1, [255, 255, 255], 1);
        right.text(
            x0 as i64 + 2,
            y0 as i64 + 2,
            &format!("{i}"),
            [255, 255, 255],
            2,
        );
    }
    let mut out = Canvas::new(w * 2, h + 48, [20, 20, 20]);
    out.paste(&left, 0, 24);
    out.paste(&right, w as i64, 24);
    out.text(6, 6, caption, [230, 230, 230], 2);
    out.text(
        6,
        h as i64 + 30,
        "plane inliers (green), below the plane (blue) | proposals",
        [230, 230, 230],
        2,
    );
    out
}

/// One line per proposal: index, box, pixels, height above the plane, track hint; and a first
/// line with the plane, or the reason there is none.
pub fn describe(outcome: &Outcome, detector: &TabletopDetector) -> String {
    let mut s = String::new();
    match detector.plane() {
        Some(p) if matches!(outcome, Outcome::Detected { .. }) => {
            let _ = writeln!(
                s,
                "plane: normal ({:.3}, {:.3}, {:.3}), camera {:.3} m above it; {outcome}",
                p.normal.x, p.normal.y, p.normal.z, p.offset_m
            );
        }
        _ => {
            let _ = writeln!(s, "{outcome}");
        }
    }
    for (i, p) in detector.proposals().iter().enumerate() {
        let [x0, y0, x1, y1] = p.box_px;
        let _ = writeln!(
            s,
            "{i:2}: box [{x0:.0}, {y0:.0}, {x1:.0}, {y1:.0}] px, {} px, {:.3} m high, {:.3} m along the table, track {}",
            p.pixels, p.height_m, p.along_table_m, p.track_hint
        );
    }
    s
}

/// Run the detector on the frame, write the picture to `out` and return the description.
///
/// # Errors
/// The dataset or the frame cannot be read, the parameters are invalid, or the PNG cannot be
/// written.
pub fn run(dataset: &Path, opts: &DetectOptions, out: &Path) -> crate::Result<String> {
    let ds = Dataset::open(dataset)?;
    let frame = ds.read_frame(&opts.scene, opts.frame)?;
    let k = ds.info().intrinsics;
    let usage = |e: crate::detect::DetectError| Error::Usage(e.to_string());
    let mut detector = TabletopDetector::new(opts.params, k.width, k.height).map_err(usage)?;
    let outcome = detector
        .propose(&frame.depth_mm, &k, opts.frame as u64)
        .map_err(usage)?;
    let caption = format!("{} frame {}: {outcome}", opts.scene, opts.frame);
    let canvas = picture(&frame.depth_mm, &k, &detector, &caption);
    super::create_parent_dir(out)?;
    canvas.save_png(out)?;
    Ok(describe(&outcome, &detector))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::source::test_data;

    #[test]
    fn writes_the_picture_and_lists_the_proposals() {
        let root = test_data::dataset("detect-cli", 1);
        let out = root.join("pictures").join("detect.png");
        let opts = DetectOptions {
            scene: "scene_1".into(),
            frame: 0,
            params: TabletopParams::default(),
        };
        let text = run(&root, &opts, &out).unwrap();
        let lines: Vec<&str> = text.lines().collect();
        assert!(lines[0].starts_with("plane: normal"), "{text}");
        assert!(lines.len() >= 2, "the mug is proposed: {text}");
        assert!(lines[1].starts_with(" 0: box ["), "{text}");
        let png = image::open(&out).unwrap();
        assert_eq!(
            (png.width(), png.height()),
            (2 * test_data::WIDTH, test_data::HEIGHT + 48)
        );
        let missing = DetectOptions {
            scene: "scene_9".into(),
            ..opts
        };
        assert!(run(&root, &missing, &out).is_err());
        let _ = std::fs::remove_dir_all(&root);
    }
}
