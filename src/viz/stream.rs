//! `icaps track --viz DIR`: one overlay picture per tracked frame (every `every`-th), drawn on
//! the tracker thread from the frame and its report: the depth, the detection masks, each
//! object's projected 3D box and axes, the outline of its reconstructed shape rendered at the
//! estimated pose, and a caption with the track, its confidence and the stage timings.
//!
//! Drawing and PNG encoding cost tens of milliseconds a picture, so a live stream with `--viz`
//! drops more frames; `every` thins the pictures out.

use super::canvas::{Canvas, Rgb};
use super::colormap::id_colour;
use super::overlay::{depth_canvas, draw_box3d, draw_mask};
use crate::frame::DepthFrame;
use crate::mesh::Mesh;
use crate::mesh::render::{DepthBuffer, Rasterizer};
use crate::sink::PoseReport;
use std::path::{Path, PathBuf};

/// Writes the overlay pictures of a stream into a folder.
#[derive(Debug)]
pub struct StreamViz {
    dir: PathBuf,
    every: u64,
    raster: Rasterizer,
    silhouette: DepthBuffer,
    /// The latest reconstructed shape of each track (canonical frame, diagonal 1).
    shapes: Vec<(u32, Mesh)>,
    written: u64,
    /// The first write that failed (the stream goes on; the caller reports it at the end).
    error: Option<super::VizError>,
}

impl StreamViz {
    /// Pictures of `width × height` frames into `dir` (created), one every `every` frames.
    ///
    /// # Errors
    /// The folder cannot be created.
    pub fn new(
        dir: &Path,
        every: u64,
        width: u32,
        height: u32,
    ) -> Result<StreamViz, super::VizError> {
        std::fs::create_dir_all(dir).map_err(|e| super::VizError {
            path: dir.to_path_buf(),
            why: e.to_string(),
        })?;
        Ok(StreamViz {
            dir: dir.to_path_buf(),
            every: every.max(1),
            raster: Rasterizer::new(),
            silhouette: DepthBuffer::new(width, height),
            shapes: Vec::new(),
            written: 0,
            error: None,
        })
    }

    /// Whether frame `index` gets a picture.
    pub fn wants(&self, index: u64) -> bool {
        index.is_multiple_of(self.every)
    }

    /// Replace track `track_id`'s reconstructed shape (canonical frame, diagonal 1).
    pub fn set_shape(&mut self, track_id: u32, mesh: Mesh) {
        match self.shapes.iter_mut().find(|(id, _)| *id == track_id) {
            Some(entry) => entry.1 = mesh,
            None => self.shapes.push((track_id, mesh)),
        }
    }

    /// Draw the picture of `frame` with its `report`.
    pub fn draw(&mut self, frame: &DepthFrame, report: &PoseReport) -> Canvas {
        let k = frame.intrinsics();
        let mut canvas = depth_canvas(frame.width(), frame.height(), frame.depth_mm());
        draw_mask(&mut canvas, frame.detection_mask(), 0.25);
        let mut caption_y = 4;
        for o in &report.objects {
            let colour = id_colour(o.track_id + 1);
            let pose = &o.camera_from_object;
            if let Some((_, mesh)) = self.shapes.iter().find(|(id, _)| *id == o.track_id) {
                self.silhouette.clear();
                self.raster
                    .draw(&mut self.silhouette, k, mesh, pose, 1 + o.track_id as u16);
                outline(&mut canvas, &self.silhouette, 1 + o.track_id as u16, colour);
            }
            draw_box3d(
                &mut canvas,
                k,
                &pose.rotation,
                &pose.translation_m,
                &o.extents_m,
                colour,
            );
            let t = &o.timings;
            let text = format!(
                "#{} {} {} conf {:.2}  {:.0}+{:.0}+{:.0}+{:.0} ms{}{}",
                o.track_id,
                o.category,
                o.state,
                o.confidence,
                t.crop_ms,
                t.encode_ms,
                t.similarity_ms + t.filter_ms,
                t.refine_ms,
                if t.refine_ms > 0.0 { " refined" } else { "" },
                if o.skipped_refinement {
                    " (refine postponed)"
                } else {
                    ""
                },
            );
            canvas.text(4, caption_y, &text, colour, 1);
            caption_y += 10;
        }
        let footer = format!("{}  frame {}", report.name, report.frame_index);
        canvas.text(4, frame.height() as i64 - 12, &footer, [255, 255, 255], 1);
        canvas
    }

    /// Draw and write the picture of `frame` if it is one of every `every`; a failed write is
    /// kept for [`StreamViz::finish`] and stops further pictures, never the stream.
    pub fn record(&mut self, frame: &DepthFrame, report: &PoseReport) {
        if self.error.is_some() || !self.wants(frame.index) {
            return;
        }
        let path = self.dir.join(format!("frame_{:06}.png", frame.index));
        match self.draw(frame, report).save_png(&path) {
            Ok(()) => self.written += 1,
            Err(e) => self.error = Some(e),
        }
    }

    /// Pictures written so far.
    pub fn written(&self) -> u64 {
        self.written
    }

    /// The folder the pictures go to.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// The number of pictures written, or the first write error.
    ///
    /// # Errors
    /// A picture could not be written.
    pub fn finish(&mut self) -> Result<u64, super::VizError> {
        match self.error.take() {
            Some(e) => Err(e),
            None => Ok(self.written),
        }
    }
}

/// Paint the border pixels of `id`'s region in `buffer` (4-neighbourhood) onto `canvas`.
fn outline(canvas: &mut Canvas, buffer: &DepthBuffer, id: u16, colour: Rgb) {
    let (w, h) = (
        canvas.width.min(buffer.width),
        canvas.height.min(buffer.height),
    );
    for y in 0..h {
        for x in 0..w {
            if buffer.instance_at(x, y) != id {
                continue;
            }
            let inside = |dx: i64, dy: i64| {
                let (nx, ny) = (x as i64 + dx, y as i64 + dy);
                nx >= 0
                    && ny >= 0
                    && (nx as u32) < w
                    && (ny as u32) < h
                    && buffer.instance_at(nx as u32, ny as u32) == id
            };
            if !(inside(1, 0) && inside(-1, 0) && inside(0, 1) && inside(0, -1)) {
                canvas.put(x as i64, y as i64, colour);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::{Intrinsics, ObjectPose};
    use crate::report::tests::report;
    use nalgebra::{UnitQuaternion, Vector3};

    #[test]
    fn a_tracked_object_is_boxed_and_outlined_where_it_projects() {
        let k = Intrinsics {
            fx: 200.0,
            fy: 200.0,
            cx: 79.5,
            cy: 59.5,
            width: 160,
            height: 120,
        };
        let mut frame = DepthFrame::new(160, 120);
        frame.set_intrinsics(k).unwrap();
        frame.depth_mm_mut().fill(900);
        let mut r = report(0, &[0]);
        r.objects[0].camera_from_object =
            ObjectPose::new(UnitQuaternion::identity(), Vector3::new(0.0, 0.0, 0.8), 0.2);
        r.objects[0].extents_m = [0.2, 0.2, 0.2];
        let dir = std::env::temp_dir().join(format!("icaps_viz_{}", std::process::id()));
        let mut viz = StreamViz::new(&dir, 2, 160, 120).unwrap();
        let colour = id_colour(1);
        let count = |c: &Canvas| c.pixels.iter().filter(|p| **p == colour).count();
        let plain = viz.draw(&frame, &r);
        let boxed = count(&plain);
        assert!(boxed > 50, "the box is drawn: {boxed} pixels");
        // A 0.1 m cube inside a 0.2 m box: its outline at 0.8 m spans ~25 px a side, ~100 more
        // pixels of the colour.
        viz.set_shape(0, crate::mesh::test_shapes::cuboid(0.25, 0.25, 0.25));
        let outlined = count(&viz.draw(&frame, &r));
        assert!(outlined > boxed + 40, "{outlined} vs {boxed}");
        // Only every second frame is written.
        for i in 0..4 {
            frame.index = i;
            viz.record(&frame, &r);
        }
        assert_eq!(viz.finish().unwrap(), 2);
        assert!(dir.join("frame_000002.png").is_file());
        assert!(!dir.join("frame_000001.png").exists());
        std::fs::remove_dir_all(&dir).ok();
    }
}
