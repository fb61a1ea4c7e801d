//! `icaps view`: a picture of one frame of a dataset, with ground truth and predictions.

use crate::dataset::Dataset;
use crate::dataset::prediction::{Prediction, read_predictions};
use crate::viz::Canvas;
use crate::viz::overlay::{
    GT_COLOUR, PRED_COLOUR, depth_canvas, draw_box3d, draw_detection, draw_mask,
};
use std::path::Path;

/// Options of `icaps view`.
#[derive(Debug, Clone)]
pub struct ViewOptions {
    pub scene: String,
    pub frame: u32,
    /// A prediction file whose boxes for this frame are drawn too.
    pub predictions: Option<std::path::PathBuf>,
}

/// Render the frame's picture (depth | depth with masks, detections, boxes) into a canvas.
///
/// # Errors
/// The dataset, the frame or the prediction file cannot be read.
pub fn render(dataset: &Path, opts: &ViewOptions) -> crate::Result<Canvas> {
    let ds = Dataset::open(dataset)?;
    let frame = ds.read_frame(&opts.scene, opts.frame)?;
    let k = ds.info().intrinsics;
    let preds: Vec<Prediction> = match &opts.predictions {
        Some(p) => read_predictions(p)?
            .into_iter()
            .filter(|p| p.sequence == opts.scene && p.frame == opts.frame)
            .collect(),
        None => Vec::new(),
    };

    let left = depth_canvas(frame.width, frame.height, &frame.depth_mm);
    let mut right = left.clone();
    draw_mask(&mut right, &frame.instance_mask, 0.35);
    for d in &frame.annotation.detections {
        draw_detection(&mut right, d);
    }
    for o in &frame.annotation.objects {
        draw_box3d(
            &mut right,
            &k,
            &o.pose.rotation,
            &o.pose.translation_m,
            &o.extents_m,
            GT_COLOUR,
        );
    }
    for p in &preds {
        let pose = p.pose();
        draw_box3d(
            &mut right,
            &k,
            &pose.rotation,
            &pose.translation_m,
            &p.extents_m,
            PRED_COLOUR,
        );
    }
    let mut out = Canvas::new(frame.width * 2, frame.height + 48, [20, 20, 20]);
    out.paste(&left, 0, 24);
    out.paste(&right, frame.width as i64, 24);
    out.text(
        6,
        6,
        &format!(
            "{} {} frame {}  t={:.2}s  depth (near red, far blue)",
            ds.info().suite,
            opts.scene,
            opts.frame,
            frame.annotation.timestamp_s
        ),
        [230, 230, 230],
        2,
    );
    let legend = if preds.is_empty() {
        "masks, detections (white), ground truth (green)".to_string()
    } else {
        format!("ground truth (green), {} predictions (red)", preds.len())
    };
    out.text(
        frame.width as i64 + 6,
        frame.height as i64 + 30,
        &legend,
        [230, 230, 230],
        2,
    );
    Ok(out)
}

/// Render and write the picture as PNG.
///
/// # Errors
/// As [`render`], or the PNG cannot be written.
pub fn run(dataset: &Path, opts: &ViewOptions, out: &Path) -> crate::Result<()> {
    let canvas = render(dataset, opts)?;
    super::create_parent_dir(out)?;
    Ok(canvas.save_png(out)?)
}
