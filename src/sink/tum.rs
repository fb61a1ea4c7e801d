//! TUM trajectory files, one per tracked object: `timestamp tx ty tz qx qy qz qw` per line
//! (seconds, metres, the unit quaternion in x y z w order), the format of the TUM RGB-D
//! benchmark tools.
//!
//! Each line is the object's `camera_from_object` pose (the object's trajectory in the camera
//! frame; the size is not part of the format). A track's file is
//! `<dir>/<stem>_track<id>.txt`, created when the track first appears.

use super::{PoseReport, PoseSink, SinkError};
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

/// Writes one TUM trajectory file per track id. Each line is formatted first and handed to
/// the buffered writer whole, so a file never ends in a partial line.
pub struct TumSink {
    dir: PathBuf,
    stem: String,
    /// Open files by track id, in order of appearance.
    files: Vec<(u32, PathBuf, BufWriter<File>)>,
    /// The line being written (reused).
    line: String,
}

impl TumSink {
    /// Write trajectories into `dir` (created if needed), named `<stem>_track<id>.txt`.
    ///
    /// # Errors
    /// [`SinkError::Io`] when the folder cannot be created.
    pub fn new(dir: impl Into<PathBuf>, stem: &str) -> Result<Self, SinkError> {
        let dir = dir.into();
        std::fs::create_dir_all(&dir).map_err(|source| SinkError::Io {
            path: dir.clone(),
            source,
        })?;
        Ok(TumSink {
            dir,
            stem: stem.to_string(),
            files: Vec::new(),
            line: String::with_capacity(128),
        })
    }

    /// The files written so far, by track id.
    pub fn paths(&self) -> impl Iterator<Item = (u32, &Path)> {
        self.files.iter().map(|(id, p, _)| (*id, p.as_path()))
    }

    /// The index in `files` of `track_id`'s open file, created with its header on first use.
    fn file(&mut self, track_id: u32) -> Result<usize, SinkError> {
        if let Some(i) = self.files.iter().position(|(id, _, _)| *id == track_id) {
            return Ok(i);
        }
        let path = self.dir.join(format!("{}_track{track_id}.txt", self.stem));
        let io = |source| SinkError::Io {
            path: path.clone(),
            source,
        };
        let mut out = BufWriter::new(File::create(&path).map_err(io)?);
        writeln!(
            out,
            "# camera_from_object of track {track_id}: timestamp tx ty tz qx qy qz qw"
        )
        .map_err(io)?;
        self.files.push((track_id, path, out));
        Ok(self.files.len() - 1)
    }
}

impl PoseSink for TumSink {
    fn publish(&mut self, out: &PoseReport) -> Result<(), SinkError> {
        use std::fmt::Write as _;
        for o in &out.objects {
            let t = o.camera_from_object.translation_m;
            let q = o.camera_from_object.rotation.quaternion();
            self.line.clear();
            // Writing into a String cannot fail.
            let _ = writeln!(
                self.line,
                "{:.6} {:.6} {:.6} {:.6} {:.6} {:.6} {:.6} {:.6}",
                out.timestamp_s, t.x, t.y, t.z, q.i, q.j, q.k, q.w
            );
            let i = self.file(o.track_id)?;
            let (_, path, file) = &mut self.files[i];
            file.write_all(self.line.as_bytes())
                .map_err(|source| SinkError::Io {
                    path: path.clone(),
                    source,
                })?;
        }
        Ok(())
    }

    /// Flush every trajectory, then sync each to its disk.
    fn finish(&mut self) -> Result<(), SinkError> {
        for (_, path, file) in &mut self.files {
            file.flush()
                .and_then(|()| file.get_ref().sync_all())
                .map_err(|source| SinkError::Io {
                    path: path.clone(),
                    source,
                })?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::report::tests::report;

    #[test]
    fn one_file_per_track_with_tum_lines() {
        let dir = std::env::temp_dir().join(format!("icaps-tum-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let mut sink = TumSink::new(&dir, "scene_2").unwrap();
        let a = report(0, &[1]);
        sink.publish(&a).unwrap();
        sink.publish(&report(1, &[1, 4])).unwrap();
        sink.finish().unwrap();
        let paths: Vec<(u32, PathBuf)> = sink.paths().map(|(i, p)| (i, p.to_owned())).collect();
        assert_eq!(paths.len(), 2);
        assert_eq!(paths[0].1, dir.join("scene_2_track1.txt"));
        let text = std::fs::read_to_string(&paths[0].1).unwrap();
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(lines.len(), 3, "{text}");
        assert!(lines[0].starts_with('#'));
        let v: Vec<f64> = lines[1].split(' ').map(|x| x.parse().unwrap()).collect();
        assert_eq!(v.len(), 8);
        let pose = &a.objects[0].camera_from_object;
        let q = pose.rotation.quaternion();
        assert_eq!(v[0], 0.0);
        assert!((v[3] - pose.translation_m.z as f64).abs() < 1e-6);
        assert!((v[4] - q.i as f64).abs() < 1e-6 && (v[7] - q.w as f64).abs() < 1e-6);
        let text4 = std::fs::read_to_string(&paths[1].1).unwrap();
        assert_eq!(text4.lines().count(), 2);
        assert!(text4.lines().nth(1).unwrap().starts_with("0.033333 "));
        std::fs::remove_dir_all(&dir).ok();
    }
}
