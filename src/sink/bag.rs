//! `--sink mcap:FILE`: our outputs recorded as a ROS 2 bag (MCAP, `ros2` profile, one file), the
//! same messages on the same topics the Zenoh sink publishes ([`super::ros2`]): every frame's
//! `vision_msgs/msg/Detection3DArray` and `tf2_msgs/msg/TFMessage`, and each track's
//! `geometry_msgs/msg/PoseStamped`. `ros2 bag play FILE` (or Foxglove) replays them; each
//! message is stamped and logged at the frame's time (`header.stamp` of the depth it came
//! from, so a bag tracked from a bag lines up with it).

use super::ros2::{FrameEncoder, Ros2Names, RosObject};
use super::{PoseReport, PoseSink, SinkError};
use crate::Category;
use crate::ros2::msg::RosTime;
use crate::ros2::{self, MsgType};
use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

/// Writes every report into a ROS 2 bag.
pub struct BagSink {
    path: PathBuf,
    writer: Option<mcap::Writer<BufWriter<File>>>,
    names: Ros2Names,
    encoder: FrameEncoder,
    schemas: [u16; 3],
    detections: u16,
    tf: u16,
    /// The pose channel of each track.
    tracks: BTreeMap<(Category, u32), u16>,
    sequence: u32,
    messages: u64,
    /// Reports whose time is no ROS 2 stamp (negative or beyond 2038): not recorded.
    unstamped: u64,
}

fn mcap_error(path: &Path, e: mcap::McapError) -> SinkError {
    SinkError::Io {
        path: path.to_path_buf(),
        source: std::io::Error::other(format!("MCAP writer: {e}")),
    }
}

impl BagSink {
    /// Create the bag at `path` (truncated if it exists), its topics named by `names`.
    ///
    /// # Errors
    /// [`SinkError::Spec`] for names that break the ROS 2 rules; `Io` when the file cannot
    /// be created.
    pub fn create(path: &Path, names: &Ros2Names) -> Result<BagSink, SinkError> {
        names.validate().map_err(|e| SinkError::Spec {
            spec: format!("mcap:{}", path.display()),
            why: e.to_string(),
        })?;
        let io = |source| SinkError::Io {
            path: path.to_path_buf(),
            source,
        };
        if let Some(folder) = path.parent().filter(|p| !p.as_os_str().is_empty()) {
            std::fs::create_dir_all(folder).map_err(io)?;
        }
        let file = File::create(path).map_err(io)?;
        let mut writer = mcap::WriteOptions::new()
            .compression(None)
            .profile("ros2")
            .library(concat!("icaps ", env!("CARGO_PKG_VERSION")))
            .create(BufWriter::new(file))
            .map_err(|e| mcap_error(path, e))?;
        let mut schema = |ty: &MsgType| {
            writer
                .add_schema(ty.name, "ros2msg", ty.definition.as_bytes())
                .map_err(|e| mcap_error(path, e))
        };
        let schemas = [
            schema(&ros2::DETECTION_3D_ARRAY)?,
            schema(&ros2::TF_MESSAGE)?,
            schema(&ros2::POSE_STAMPED)?,
        ];
        let none = BTreeMap::new();
        let detections = writer
            .add_channel(schemas[0], &names.detections_topic(), "cdr", &none)
            .map_err(|e| mcap_error(path, e))?;
        let tf = writer
            .add_channel(schemas[1], &names.tf_topic(), "cdr", &none)
            .map_err(|e| mcap_error(path, e))?;
        Ok(BagSink {
            path: path.to_path_buf(),
            writer: Some(writer),
            names: names.clone(),
            encoder: FrameEncoder::new(&names.frame_id),
            schemas,
            detections,
            tf,
            tracks: BTreeMap::new(),
            sequence: 0,
            messages: 0,
            unstamped: 0,
        })
    }

    fn write(
        writer: &mut mcap::Writer<BufWriter<File>>,
        path: &Path,
        channel_id: u16,
        sequence: u32,
        log_time: u64,
        bytes: &[u8],
    ) -> Result<(), SinkError> {
        let header = mcap::records::MessageHeader {
            channel_id,
            sequence,
            log_time,
            publish_time: log_time,
        };
        writer
            .write_to_known_channel(&header, bytes)
            .map_err(|e| mcap_error(path, e))
    }
}

impl PoseSink for BagSink {
    fn publish(&mut self, out: &PoseReport) -> Result<(), SinkError> {
        let Some(writer) = self.writer.as_mut() else {
            return Err(SinkError::Io {
                path: self.path.clone(),
                source: std::io::Error::other("published after finish"),
            });
        };
        let Some(stamp) = RosTime::from_seconds(out.timestamp_s).filter(|t| t.sec >= 0) else {
            self.unstamped += 1;
            return Ok(());
        };
        let log_time =
            u64::from(stamp.sec.unsigned_abs()) * 1_000_000_000 + u64::from(stamp.nanosec);
        let objects: heapless::Vec<RosObject, { crate::report::MAX_TRACKS }> =
            out.objects.iter().map(RosObject::of).collect();
        self.sequence += 1;
        let seq = self.sequence;
        for o in &objects {
            let key = (o.category, o.track_id);
            let channel = match self.tracks.get(&key) {
                Some(&c) => c,
                None => {
                    let topic = self.names.topic(o.category, o.track_id);
                    let c = writer
                        .add_channel(self.schemas[2], &topic, "cdr", &BTreeMap::new())
                        .map_err(|e| mcap_error(&self.path, e))?;
                    self.tracks.insert(key, c);
                    c
                }
            };
            let bytes = self.encoder.pose(stamp, o);
            Self::write(writer, &self.path, channel, seq, log_time, bytes)?;
        }
        let bytes = self.encoder.detections(stamp, &objects);
        Self::write(writer, &self.path, self.detections, seq, log_time, bytes)?;
        let bytes = self.encoder.tf(stamp, &objects);
        Self::write(writer, &self.path, self.tf, seq, log_time, bytes)?;
        self.messages += objects.len() as u64 + 2;
        Ok(())
    }

    /// Write the bag's summary and close it (synced).
    fn finish(&mut self) -> Result<(), SinkError> {
        let Some(mut writer) = self.writer.take() else {
            return Ok(());
        };
        writer.finish().map_err(|e| mcap_error(&self.path, e))?;
        let io = |source| SinkError::Io {
            path: self.path.clone(),
            source,
        };
        let file = writer
            .into_inner()
            .into_inner()
            .map_err(|e| io(e.into_error()))?;
        file.sync_all().map_err(io)
    }

    fn notes(&self, out: &mut Vec<String>) {
        let mut line = format!(
            "bag {}: {} messages on {} topics ({}, {} and a pose topic per track)",
            self.path.display(),
            self.messages,
            self.tracks.len() + 2,
            self.names.detections_topic(),
            self.names.tf_topic()
        );
        if self.unstamped > 0 {
            line += &format!(
                "; {} frames not recorded: their time is no ROS 2 stamp",
                self.unstamped
            );
        }
        out.push(line);
    }
}

impl Drop for BagSink {
    fn drop(&mut self) {
        let _ = self.finish();
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::report::tests::report;
    use crate::source::rosbag::bag_files;

    #[test]
    fn a_bag_of_poses_detections_and_transforms_is_written_and_reads_back() {
        let dir = std::env::temp_dir().join(format!("icaps_bag_sink_{}", std::process::id()));
        let path = dir.join("out.mcap");
        let names = Ros2Names::default();
        let mut sink = BagSink::create(&path, &names).unwrap();
        sink.publish(&report(0, &[2, 5])).unwrap();
        sink.publish(&report(1, &[2])).unwrap();
        sink.finish().unwrap();
        let mut notes = Vec::new();
        sink.notes(&mut notes);
        // Two frames: 2 + 1 poses, and a Detection3DArray and a TFMessage each.
        assert!(notes[0].contains("7 messages on 4 topics"), "{notes:?}");
        assert_eq!(bag_files(&path).unwrap(), vec![path.clone()]);
        let bytes = std::fs::read(&path).unwrap();
        let summary = mcap::Summary::read(&bytes).unwrap().unwrap();
        let mut topics: Vec<(String, String, u64)> = summary
            .channels
            .values()
            .map(|c| {
                let count = summary
                    .stats
                    .as_ref()
                    .and_then(|s| s.channel_message_counts.get(&c.id).copied())
                    .unwrap_or(0);
                let schema = c.schema.as_ref().map_or(String::new(), |s| s.name.clone());
                (c.topic.clone(), schema, count)
            })
            .collect();
        topics.sort();
        assert_eq!(
            topics,
            vec![
                (
                    "/icaps/can_2/pose".into(),
                    ros2::POSE_STAMPED.name.into(),
                    2
                ),
                (
                    "/icaps/can_5/pose".into(),
                    ros2::POSE_STAMPED.name.into(),
                    1
                ),
                (
                    "/icaps/detections".into(),
                    ros2::DETECTION_3D_ARRAY.name.into(),
                    2
                ),
                ("/tf".into(), ros2::TF_MESSAGE.name.into(), 2),
            ]
        );
        let bad = Ros2Names {
            namespace: "robot".into(),
            ..Ros2Names::default()
        };
        assert!(BagSink::create(&dir.join("bad.mcap"), &bad).is_err());
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
