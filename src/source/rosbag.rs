//! Replay of a ROS 2 bag (rosbag2, MCAP storage): `sensor_msgs/Image` depth with its
//! `sensor_msgs/CameraInfo`, and a writer of such a bag.
//!
//! # What is read
//! - **The bag**: one `.mcap` file, or a rosbag2 folder (what `ros2 bag record -s mcap` leaves:
//!   `metadata.yaml` and the files it lists under `relative_file_paths`, read in that order).
//!   MCAP records are framed and parsed by the `mcap` crate (streaming, with `LinearReader`; a
//!   bag is never loaded whole); chunks may be uncompressed, zstd (the MCAP writer's default,
//!   decoded by `ruzstd`) or lz4 (`lz4_flex`), and their CRC is checked when one was written.
//! - **The depth topic**: the `#TOPIC` of the spec, or else the one `sensor_msgs/msg/Image`
//!   topic whose images are depth: `16UC1` (or `mono16`) millimetres, or `32FC1` metres (REP 118;
//!   NaN, infinite and non-positive values are no data). Messages are CDR
//!   ([`crate::ros2::msg::decode_image`]).
//! - **The camera**: the `sensor_msgs/msg/CameraInfo` topic beside the depth topic
//!   (`…/camera_info` in the same namespace), else the bag's only one; its `k` gives fx, fy, cx,
//!   cy. A camera file given on the command line replaces it. Distortion is not modelled (depth
//!   topics are normally rectified); a distorted camera is said once.
//! - **Time**: each frame's `header.stamp` (the sensor's time; the message's log time when the
//!   stamp is zero). Frames are released in stamp order through a window of
//!   [`REORDER_WINDOW`] frames: a frame logged up to that many frames late takes its place, one
//!   later still, or a second frame with a stamp already released, is dropped; gaps longer than
//!   1.5 nominal intervals count their missing frames. Every such event is counted and printed
//!   at the end ([`DepthSource::notes`]).
//!
//! Frames carry no detections (a detector adapter or `--detections` adds them).

use super::recorded::{DepthScale, rate_from_timestamps, release_depth_frame};
use super::{DepthSource, Pacer, Pacing, SourceError, SourceStatus};
use crate::dataset::DatasetError;
use crate::frame::{DepthFrame, MAX_IMAGE_SIDE_PX};
use crate::geometry::Intrinsics;
use crate::ros2;
use crate::ros2::msg::{self, RosTime};
use mcap::records::{Record, op};
use mcap::sans_io::linear_reader::{LinearReadEvent, LinearReader, LinearReaderOptions};
use std::collections::{BTreeMap, HashMap};
use std::fs::File;
use std::io::Read;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// The ROS 2 type of depth images.
const IMAGE_TYPE: &str = ros2::IMAGE.name;
/// The ROS 2 type of camera intrinsics.
const CAMERA_INFO_TYPE: &str = ros2::CAMERA_INFO.name;

/// Frames a late message may be behind and still be released in stamp order.
pub const REORDER_WINDOW: usize = 8;

/// The longest record or decompressed chunk read, bytes: two of the largest images read (a
/// 4096² `32FC1` image is 64 MiB); rosbag2's chunks are a few MiB. A record or chunk that
/// says it is larger is refused before anything is allocated for it.
pub const MAX_RECORD_BYTES: usize = 128 << 20;

/// The most read from a bag file in one call, bytes.
const READ_BYTES: usize = 1 << 20;

/// A depth image's pixel format, from `sensor_msgs/image_encodings.hpp`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DepthEncoding {
    /// `16UC1` or `mono16`: unsigned 16-bit, millimetres (REP 118) unless told otherwise.
    U16,
    /// `32FC1`: 32-bit float, metres (REP 118).
    F32Metres,
}

impl DepthEncoding {
    /// The encoding named `name`, `None` for one that is not depth.
    pub fn parse(name: &str) -> Option<DepthEncoding> {
        match name {
            "16UC1" | "mono16" => Some(DepthEncoding::U16),
            "32FC1" => Some(DepthEncoding::F32Metres),
            _ => None,
        }
    }

    /// Bytes per pixel.
    pub fn pixel_bytes(self) -> usize {
        match self {
            DepthEncoding::U16 => 2,
            DepthEncoding::F32Metres => 4,
        }
    }
}

// ---------------------------------------------------------------------------------------------
// Reading MCAP records, streaming.

/// One record of a bag, as far as a depth reader cares. A message's payload stays in the
/// reader's buffer: [`BagReader::payload`].
enum Item {
    Schema {
        id: u16,
        name: String,
    },
    Channel(ChannelInfo),
    Message {
        channel: u16,
        log_time_ns: u64,
        payload: Payload,
    },
}

/// Where a message's payload lies in a [`BagReader`]'s buffers.
#[derive(Debug, Clone, Copy)]
struct Payload {
    in_chunk: bool,
    start: usize,
    end: usize,
}

/// A channel of one file: its topic, the type of its schema and its message encoding.
#[derive(Debug, Clone)]
struct ChannelInfo {
    id: u16,
    schema_id: u16,
    topic: String,
    message_encoding: String,
}

/// Streams the records of one `.mcap` file, chunks decompressed into one reused buffer.
struct BagReader {
    path: PathBuf,
    file: File,
    linear: LinearReader,
    /// The decompressed records of the current chunk, and the offset of the next one.
    chunk: Vec<u8>,
    chunk_at: Option<usize>,
    /// A copy of the last top-level message record (rare: rosbag2 writes chunks).
    message: Vec<u8>,
    /// ruzstd's decoder, reused across chunks.
    zstd: ruzstd::decoding::FrameDecoder,
}

fn bag_error(path: &Path, what: impl std::fmt::Display) -> DatasetError {
    DatasetError::invalid(path, format!("not a readable MCAP bag: {what}"))
}

/// Bytes of a Message record before its payload: channel id (u16), sequence (u32), log time
/// and publish time (u64 each), little-endian (MCAP specification, "Message").
const MESSAGE_HEADER_LEN: usize = 2 + 4 + 8 + 8;

impl BagReader {
    fn open(path: &Path) -> Result<Self, DatasetError> {
        let file = File::open(path).map_err(|e| DatasetError::io(path, e, "ROS 2 bag (MCAP)"))?;
        let options = LinearReaderOptions::default()
            .with_emit_chunks(true)
            .with_record_length_limit(MAX_RECORD_BYTES);
        Ok(BagReader {
            path: path.to_path_buf(),
            file,
            linear: LinearReader::new_with_options(options),
            chunk: Vec::new(),
            chunk_at: None,
            message: Vec::new(),
            zstd: ruzstd::decoding::FrameDecoder::new(),
        })
    }

    /// A message's payload.
    fn payload(&self, p: Payload) -> &[u8] {
        let buf = if p.in_chunk {
            &self.chunk
        } else {
            &self.message
        };
        &buf[p.start..p.end]
    }

    /// The next schema, channel or message, `None` at the end of the file.
    ///
    /// # Errors
    /// `Invalid` naming the file for anything the MCAP format does not allow (bad magic,
    /// truncation, a bad CRC, an unknown compression, an oversized record); `Io`.
    fn next(&mut self) -> Result<Option<Item>, DatasetError> {
        let bad = |e: &dyn std::fmt::Display| bag_error(&self.path, e);
        loop {
            if let Some(at) = self.chunk_at {
                match next_chunk_record(&self.chunk, at).map_err(|e| bad(&e))? {
                    None => self.chunk_at = None,
                    Some((opcode, start, end)) => {
                        self.chunk_at = Some(end);
                        if let Some(item) = parse_item(opcode, &self.chunk, start, end, true)
                            .map_err(|e| bad(&e))?
                        {
                            return Ok(Some(item));
                        }
                    }
                }
                continue;
            }
            let Some(event) = self.linear.next_event() else {
                return Ok(None);
            };
            match event.map_err(|e| bag_error(&self.path, e))? {
                LinearReadEvent::ReadRequest(n) => {
                    // At most READ_BYTES at a time: the reader's buffer grows with what the
                    // file holds, not with the length a (possibly hostile) record claims.
                    let buf = self.linear.insert(n.min(READ_BYTES));
                    let read = self
                        .file
                        .read(buf)
                        .map_err(|e| DatasetError::io(&self.path, e, "ROS 2 bag (MCAP)"))?;
                    self.linear.notify_read(read);
                }
                LinearReadEvent::Record { opcode, data } => {
                    if opcode == op::CHUNK {
                        check_field_lengths(opcode, data).map_err(|e| bag_error(&self.path, e))?;
                        let record = mcap::parse_record(opcode, data)
                            .map_err(|e| bag_error(&self.path, e))?;
                        let Record::Chunk { header, data } = record else {
                            return Err(bag_error(&self.path, "a chunk record that is no chunk"));
                        };
                        decompress_chunk(&header, &data, &mut self.chunk, &mut self.zstd)
                            .map_err(|e| bag_error(&self.path, e))?;
                        self.chunk_at = Some(0);
                    } else if opcode == op::MESSAGE {
                        self.message.clear();
                        self.message.extend_from_slice(data);
                        let end = self.message.len();
                        return parse_item(opcode, &self.message, 0, end, false)
                            .map_err(|e| bag_error(&self.path, e));
                    } else if let Some(item) = parse_item(opcode, data, 0, data.len(), false)
                        .map_err(|e| bag_error(&self.path, e))?
                    {
                        return Ok(Some(item));
                    }
                }
            }
        }
    }
}

/// The record at `at` of a decompressed chunk's records (opcode u8, length u64, body): its
/// opcode and body range, `None` at the end.
fn next_chunk_record(records: &[u8], at: usize) -> Result<Option<(u8, usize, usize)>, String> {
    if at == records.len() {
        return Ok(None);
    }
    let head = records
        .get(at..at + 9)
        .ok_or_else(|| format!("a chunk's records end inside a record header at byte {at}"))?;
    let opcode = head[0];
    let len = u64::from_le_bytes(head[1..9].try_into().map_err(|_| "record header")?);
    let start = at + 9;
    let end = usize::try_from(len)
        .ok()
        .and_then(|l| start.checked_add(l))
        .filter(|&e| e <= records.len())
        .ok_or_else(|| format!("a chunk's record at byte {at} claims {len} bytes, past its end"))?;
    Ok(Some((opcode, start, end)))
}

/// The schema, channel or message in `buf[start..end]` (a record's body of `opcode`); `None`
/// for any other record.
/// Check that every length a chunk, schema or channel record gives for its strings, maps and
/// byte fields fits in the record, before the `mcap` crate parses it: its parser reserves
/// what a length field says before it finds the bytes missing (a 4-byte length could ask
/// for 4 GiB; libFuzzer's `ros_bag` target found a chunk whose compression name asked for
/// 2 GB).
fn check_field_lengths(opcode: u8, body: &[u8]) -> Result<(), String> {
    struct Fields<'a> {
        rest: &'a [u8],
    }
    impl Fields<'_> {
        fn skip(&mut self, n: u64, what: &str) -> Result<(), String> {
            let n = usize::try_from(n)
                .ok()
                .filter(|&n| n <= self.rest.len())
                .ok_or_else(|| {
                    format!(
                        "a record whose {what} claims {n} bytes, {} left in it",
                        self.rest.len()
                    )
                })?;
            self.rest = &self.rest[n..];
            Ok(())
        }
        fn uint(&mut self, bytes: usize, what: &str) -> Result<u64, String> {
            let Some((head, rest)) = self.rest.split_at_checked(bytes) else {
                return Err(format!("a record cut inside its {what}"));
            };
            self.rest = rest;
            let mut v = [0u8; 8];
            v[..bytes].copy_from_slice(head);
            Ok(u64::from_le_bytes(v))
        }
        /// A u32-prefixed string or byte field.
        fn prefixed(&mut self, what: &str) -> Result<(), String> {
            let n = self.uint(4, what)?;
            self.skip(n, what)
        }
    }
    let mut f = Fields { rest: body };
    match opcode {
        op::CHUNK => {
            f.skip(28, "time range, size and CRC")?;
            f.prefixed("compression name")?;
            let n = f.uint(8, "records length")?;
            f.skip(n, "records")
        }
        op::SCHEMA => {
            f.skip(2, "id")?;
            f.prefixed("name")?;
            f.prefixed("encoding")?;
            f.prefixed("data")
        }
        op::CHANNEL => {
            f.skip(4, "ids")?;
            f.prefixed("topic")?;
            f.prefixed("message encoding")?;
            let n = f.uint(4, "metadata length")?;
            let Some((map, _)) = f.rest.split_at_checked(n as usize) else {
                return Err(format!("a channel whose metadata claims {n} bytes"));
            };
            let mut m = Fields { rest: map };
            while !m.rest.is_empty() {
                m.prefixed("metadata key")?;
                m.prefixed("metadata value")?;
            }
            Ok(())
        }
        _ => Ok(()),
    }
}

fn parse_item(
    opcode: u8,
    buf: &[u8],
    start: usize,
    end: usize,
    in_chunk: bool,
) -> Result<Option<Item>, String> {
    let body = &buf[start..end];
    match opcode {
        op::MESSAGE => {
            if body.len() < MESSAGE_HEADER_LEN {
                return Err(format!("a message record of {} bytes", body.len()));
            }
            let channel = u16::from_le_bytes([body[0], body[1]]);
            let log_time_ns = u64::from_le_bytes(body[6..14].try_into().map_err(|_| "header")?);
            Ok(Some(Item::Message {
                channel,
                log_time_ns,
                payload: Payload {
                    in_chunk,
                    start: start + MESSAGE_HEADER_LEN,
                    end,
                },
            }))
        }
        op::SCHEMA | op::CHANNEL => {
            check_field_lengths(opcode, body)?;
            match mcap::parse_record(opcode, body).map_err(|e| e.to_string())? {
                Record::Schema { header, .. } => Ok(Some(Item::Schema {
                    id: header.id,
                    name: header.name,
                })),
                Record::Channel(c) => Ok(Some(Item::Channel(ChannelInfo {
                    id: c.id,
                    schema_id: c.schema_id,
                    topic: c.topic,
                    message_encoding: c.message_encoding,
                }))),
                _ => Ok(None),
            }
        }
        _ => Ok(None),
    }
}

/// Decompress a chunk's records into `out` (reused), checking the uncompressed size against
/// [`MAX_RECORD_BYTES`] first and the CRC when the writer recorded one. The output grows with
/// what actually decompresses, never with what the header claims: a few bytes of a hostile
/// file that claim a 100 MiB chunk allocate nothing for it.
fn decompress_chunk(
    header: &mcap::records::ChunkHeader,
    data: &[u8],
    out: &mut Vec<u8>,
    zstd: &mut ruzstd::decoding::FrameDecoder,
) -> Result<(), String> {
    let size = usize::try_from(header.uncompressed_size)
        .ok()
        .filter(|&s| s <= MAX_RECORD_BYTES)
        .ok_or_else(|| {
            format!(
                "a chunk of {} bytes uncompressed (at most {MAX_RECORD_BYTES} are read)",
                header.uncompressed_size
            )
        })?;
    out.clear();
    match header.compression.as_str() {
        "" => out.extend_from_slice(data),
        "zstd" => {
            let zstd_error =
                |e: &dyn std::fmt::Display| format!("a zstd chunk does not decompress: {e}");
            let mut input = data;
            while !input.is_empty() {
                zstd.init(&mut input).map_err(|e| zstd_error(&e))?;
                loop {
                    zstd.decode_blocks(
                        &mut input,
                        ruzstd::decoding::BlockDecodingStrategy::UptoBytes(1 << 20),
                    )
                    .map_err(|e| zstd_error(&e))?;
                    // Keeps the window until the frame is finished, then drains it all.
                    zstd.collect_to_writer(&mut *out)
                        .map_err(|e| zstd_error(&e))?;
                    if out.len() > size {
                        return Err(format!(
                            "a chunk decompresses to more than the {size} bytes its header says"
                        ));
                    }
                    if zstd.is_finished() {
                        break;
                    }
                }
            }
        }
        "lz4" => {
            lz4_flex::frame::FrameDecoder::new(data)
                .take(size as u64 + 1)
                .read_to_end(out)
                .map_err(|e| format!("an lz4 chunk does not decompress: {e}"))?;
        }
        other => {
            return Err(format!(
                "chunks compressed with `{other}` are not read (uncompressed, zstd and lz4 are)"
            ));
        }
    }
    if out.len() != size {
        return Err(format!(
            "a chunk decompresses to {} bytes, its header says {size}",
            out.len()
        ));
    }
    if header.uncompressed_crc != 0 && crc32fast::hash(out) != header.uncompressed_crc {
        return Err("a chunk's CRC does not match its records (the file is corrupt)".into());
    }
    Ok(())
}

// ---------------------------------------------------------------------------------------------
// The bag: its files, its topics, its camera.

/// The `.mcap` files of a bag: `path` itself, or the files a rosbag2 folder's `metadata.yaml`
/// lists under `relative_file_paths` (else the folder's `*.mcap`, by name).
///
/// # Errors
/// `Invalid` for a folder without `.mcap` files or a listed file that is missing.
pub fn bag_files(path: &Path) -> Result<Vec<PathBuf>, DatasetError> {
    if !path.is_dir() {
        return Ok(vec![path.to_path_buf()]);
    }
    let metadata = path.join("metadata.yaml");
    let mut files = Vec::new();
    if let Ok(text) = std::fs::read_to_string(&metadata) {
        files = listed_files(&text)
            .into_iter()
            .map(|f| path.join(f))
            .collect();
        files.retain(|f| f.extension().is_some_and(|e| e == "mcap"));
        if let Some(missing) = files.iter().find(|f| !f.is_file()) {
            return Err(DatasetError::invalid(
                &metadata,
                format!("lists {}, which is not there", missing.display()),
            ));
        }
    }
    if files.is_empty() {
        let entries =
            std::fs::read_dir(path).map_err(|e| DatasetError::io(path, e, "ROS 2 bag folder"))?;
        files = entries
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.extension().is_some_and(|e| e == "mcap"))
            .collect();
        files.sort();
    }
    if files.is_empty() {
        return Err(DatasetError::invalid(
            path,
            "holds no .mcap file (a rosbag2 folder recorded with `-s mcap`, or give the file)",
        ));
    }
    Ok(files)
}

/// The items of `relative_file_paths:` in rosbag2's `metadata.yaml` (a block list of plain
/// scalars, as rosbag2 and rosbags write it).
fn listed_files(yaml: &str) -> Vec<String> {
    let mut out = Vec::new();
    let mut lines = yaml
        .lines()
        .skip_while(|l| l.trim() != "relative_file_paths:");
    if lines.next().is_none() {
        return out;
    }
    for line in lines {
        match line.trim_start().strip_prefix("- ") {
            Some(item) => out.push(item.trim().trim_matches(['"', '\'']).to_string()),
            None => break,
        }
    }
    out
}

/// A topic of a bag, as the first pass saw it.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct TopicSummary {
    /// The ROS 2 type of its schema (`sensor_msgs/msg/Image`).
    pub type_name: String,
    pub message_encoding: String,
    pub messages: u64,
    /// For image topics: the first image's encoding and size.
    pub image: Option<(String, u32, u32)>,
}

/// What the first pass over a bag found.
#[derive(Debug, Clone, Default)]
struct Catalogue {
    topics: BTreeMap<String, TopicSummary>,
    /// The first `CameraInfo` of each camera-info topic.
    cameras: BTreeMap<String, CameraInfoSummary>,
    /// The stamps of each image topic's messages, seconds, in file order.
    stamps: HashMap<String, Vec<f64>>,
}

/// The fields of a `CameraInfo` the source uses.
#[derive(Debug, Clone, Copy, PartialEq)]
struct CameraInfoSummary {
    width: u32,
    height: u32,
    k: [f64; 9],
    distorted: bool,
}

/// A message's time, seconds: its header stamp, or its log time when the stamp is zero.
fn stamp_s(stamp: RosTime, log_time_ns: u64) -> f64 {
    if stamp == RosTime::default() {
        log_time_ns as f64 * 1e-9
    } else {
        stamp.as_seconds()
    }
}

/// Read every file once: topics, types, counts, the first image of each image topic and the
/// first camera of each camera-info topic.
fn catalogue(files: &[PathBuf]) -> Result<Catalogue, DatasetError> {
    let mut cat = Catalogue::default();
    for path in files {
        let mut reader = BagReader::open(path)?;
        let mut schemas: HashMap<u16, String> = HashMap::new();
        let mut channels: HashMap<u16, ChannelInfo> = HashMap::new();
        while let Some(item) = reader.next()? {
            match item {
                Item::Schema { id, name } => {
                    schemas.insert(id, name);
                }
                Item::Channel(c) => {
                    let type_name = schemas.get(&c.schema_id).cloned().unwrap_or_default();
                    let topic = cat.topics.entry(c.topic.clone()).or_default();
                    topic.type_name = type_name;
                    topic.message_encoding.clone_from(&c.message_encoding);
                    channels.insert(c.id, c);
                }
                Item::Message {
                    channel,
                    log_time_ns,
                    payload,
                } => {
                    let Some(c) = channels.get(&channel) else {
                        return Err(bag_error(
                            path,
                            format!("a message on channel {channel}, which was never declared"),
                        ));
                    };
                    let Some(topic) = cat.topics.get_mut(&c.topic) else {
                        continue;
                    };
                    topic.messages += 1;
                    if c.message_encoding != "cdr" {
                        continue;
                    }
                    let bytes = reader.payload(payload);
                    match topic.type_name.as_str() {
                        IMAGE_TYPE => {
                            // A message that does not decode is the fill pass's to report.
                            if let Ok(img) = msg::decode_image(bytes) {
                                if topic.image.is_none() {
                                    topic.image =
                                        Some((img.encoding.to_string(), img.width, img.height));
                                }
                                let t = stamp_s(img.stamp, log_time_ns);
                                match cat.stamps.get_mut(&c.topic) {
                                    Some(stamps) => stamps.push(t),
                                    None => {
                                        cat.stamps.insert(c.topic.clone(), vec![t]);
                                    }
                                }
                            }
                        }
                        CAMERA_INFO_TYPE if !cat.cameras.contains_key(&c.topic) => {
                            if let Ok(k) = msg::decode_camera_info(bytes) {
                                cat.cameras.insert(
                                    c.topic.clone(),
                                    CameraInfoSummary {
                                        width: k.width,
                                        height: k.height,
                                        k: k.k,
                                        distorted: k.distorted,
                                    },
                                );
                            }
                        }
                        _ => {}
                    }
                }
            }
        }
    }
    Ok(cat)
}

/// The topics of a bag, one line each, for messages.
fn topic_lines(cat: &Catalogue) -> String {
    let mut s = String::new();
    for (name, t) in &cat.topics {
        let image = t
            .image
            .as_ref()
            .map_or(String::new(), |(e, w, h)| format!(", {e} {w}×{h}"));
        s.push_str(&format!(
            "\n  {name} ({}, {} messages{image})",
            t.type_name, t.messages
        ));
    }
    s
}

/// The depth topic: `wanted`, or the bag's only depth image topic.
fn choose_depth_topic(
    path: &Path,
    cat: &Catalogue,
    wanted: Option<&str>,
) -> Result<(String, DepthEncoding), DatasetError> {
    let is_depth = |t: &TopicSummary| {
        t.image
            .as_ref()
            .and_then(|(e, _, _)| DepthEncoding::parse(e))
    };
    if let Some(name) = wanted {
        let t = cat.topics.get(name).ok_or_else(|| {
            DatasetError::invalid(
                path,
                format!("has no topic {name}; its topics:{}", topic_lines(cat)),
            )
        })?;
        if t.message_encoding != "cdr" {
            return Err(DatasetError::invalid(
                path,
                format!(
                    "topic {name} holds `{}` messages; ROS 2 bags hold `cdr` (a ROS 1 bag: \
                     convert it with `rosbags-convert`)",
                    t.message_encoding
                ),
            ));
        }
        return match is_depth(t) {
            Some(e) => Ok((name.to_string(), e)),
            None => Err(DatasetError::invalid(
                path,
                format!(
                    "topic {name} is not depth images (16UC1, mono16 or 32FC1 {IMAGE_TYPE}); \
                     its topics:{}",
                    topic_lines(cat)
                ),
            )),
        };
    }
    let depth: Vec<(&String, DepthEncoding)> = cat
        .topics
        .iter()
        .filter(|(_, t)| t.message_encoding == "cdr")
        .filter_map(|(n, t)| is_depth(t).map(|e| (n, e)))
        .collect();
    match depth.as_slice() {
        [(name, e)] => Ok(((*name).clone(), *e)),
        [] => Err(DatasetError::invalid(
            path,
            format!(
                "has no depth image topic (16UC1, mono16 or 32FC1 {IMAGE_TYPE}); its topics:{}",
                topic_lines(cat)
            ),
        )),
        _ => Err(DatasetError::invalid(
            path,
            format!(
                "has several depth topics; name one as mcap:BAG#TOPIC. Its topics:{}",
                topic_lines(cat)
            ),
        )),
    }
}

/// The camera of `depth_topic`: the `camera_info` beside it, else the bag's only one.
fn choose_camera(
    path: &Path,
    cat: &Catalogue,
    depth_topic: &str,
) -> Result<(String, CameraInfoSummary), DatasetError> {
    let sibling = match depth_topic.rsplit_once('/') {
        Some((ns, _)) => format!("{ns}/camera_info"),
        None => "camera_info".to_string(),
    };
    if let Some(k) = cat.cameras.get(&sibling) {
        return Ok((sibling, *k));
    }
    if cat.cameras.len() == 1
        && let Some((name, k)) = cat.cameras.iter().next()
    {
        return Ok((name.clone(), *k));
    }
    Err(DatasetError::invalid(
        path,
        format!(
            "no {CAMERA_INFO_TYPE} at {sibling}{}; give the camera with --camera FILE \
             (firmware_config/cameras/*.toml format). Its topics:{}",
            if cat.cameras.is_empty() {
                String::new()
            } else {
                " and several elsewhere".to_string()
            },
            topic_lines(cat)
        ),
    ))
}

/// The intrinsics of a `CameraInfo`, checked as a camera file is.
fn intrinsics_of(
    path: &Path,
    topic: &str,
    k: &CameraInfoSummary,
) -> Result<Intrinsics, DatasetError> {
    let [fx, _, cx, _, fy, cy, ..] = k.k;
    let bad = |what: String| DatasetError::invalid(path, format!("camera {topic}: {what}"));
    if !(1..=MAX_IMAGE_SIDE_PX).contains(&k.width) || !(1..=MAX_IMAGE_SIDE_PX).contains(&k.height) {
        return Err(bad(format!(
            "{}×{} pixels (1 to {MAX_IMAGE_SIDE_PX} a side)",
            k.width, k.height
        )));
    }
    let positive = |v: f64| v.is_finite() && v > 0.0 && v <= 1e5;
    if !positive(fx) || !positive(fy) {
        return Err(bad(format!("fx {fx}, fy {fy} (positive, at most 1e5)")));
    }
    let inside = |c: f64, side: u32| c.is_finite() && (-0.5..=f64::from(side) - 0.5).contains(&c);
    if !inside(cx, k.width) || !inside(cy, k.height) {
        return Err(bad(format!(
            "principal point ({cx}, {cy}) outside the image"
        )));
    }
    Ok(Intrinsics {
        fx: fx as f32,
        fy: fy as f32,
        cx: cx as f32,
        cy: cy as f32,
        width: k.width,
        height: k.height,
    })
}

// ---------------------------------------------------------------------------------------------
// The source.

/// What a bag's replay dropped, reordered or could not read, for [`DepthSource::notes`].
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct BagCounts {
    /// Frames logged after later ones and put back in stamp order.
    pub reordered: u64,
    /// Frames logged too late for the window (their place was already released): dropped.
    pub late: u64,
    /// Frames with a stamp already seen: dropped.
    pub duplicates: u64,
    /// Frames missing from the stream, from the gaps between stamps.
    pub missing: u64,
    /// Messages on the depth topic that did not decode or did not fit the camera: skipped.
    pub unreadable: u64,
}

/// A depth message waiting in the reorder window: its stamp, seconds, and its CDR bytes.
struct Waiting {
    stamp_s: f64,
    bytes: Vec<u8>,
}

/// A ROS 2 bag's depth topic, frame by frame, in stamp order.
pub struct RosbagSource {
    name: String,
    files: Vec<PathBuf>,
    topic: String,
    encoding: DepthEncoding,
    intrinsics: Intrinsics,
    scale: DepthScale,
    rate_hz: f32,
    messages: u64,
    /// The camera's source, and whether its distortion is ignored, for the notes.
    camera_note: String,
    // The stream.
    file_index: usize,
    reader: Option<BagReader>,
    schemas: HashMap<u16, String>,
    depth_channel: Option<u16>,
    window: Vec<Waiting>,
    spare: Vec<Vec<u8>>,
    released: u64,
    last_released_s: Option<f64>,
    counts: BagCounts,
    pacer: Pacer,
}

impl RosbagSource {
    /// Open the bag at `path` (a `.mcap` file or a rosbag2 folder) and read it once for its
    /// topics: the depth topic is `topic`, or the only depth topic; the camera is `camera`, or
    /// the bag's `CameraInfo` ([module docs](self)). `u16_scale` is the depth unit of 16-bit
    /// images (REP 118: millimetres).
    ///
    /// # Errors
    /// [`SourceError::Recording`] naming the file: not a bag, no such or no depth topic, several
    /// depth topics and none named, no camera, a camera of another size than the images.
    pub fn open(
        path: &Path,
        topic: Option<&str>,
        camera: Option<Intrinsics>,
        u16_scale: DepthScale,
        pacing: Pacing,
    ) -> Result<Self, SourceError> {
        let files = bag_files(path).map_err(SourceError::Recording)?;
        let cat = catalogue(&files).map_err(SourceError::Recording)?;
        let (topic, encoding) =
            choose_depth_topic(path, &cat, topic).map_err(SourceError::Recording)?;
        let summary = &cat.topics[&topic];
        let (_, width, height) = summary.image.clone().unwrap_or_default();
        let (intrinsics, camera_note) = match camera {
            Some(k) => (k, "the camera file given".to_string()),
            None => {
                let (info_topic, k) =
                    choose_camera(path, &cat, &topic).map_err(SourceError::Recording)?;
                let intrinsics =
                    intrinsics_of(path, &info_topic, &k).map_err(SourceError::Recording)?;
                let distorted = if k.distorted {
                    " (its distortion is not modelled: depth is taken as rectified)"
                } else {
                    ""
                };
                (intrinsics, format!("{info_topic}{distorted}"))
            }
        };
        if (intrinsics.width, intrinsics.height) != (width, height) {
            return Err(SourceError::Recording(DatasetError::invalid(
                path,
                format!(
                    "{topic}'s images are {width}×{height}, the camera ({camera_note}) is {}×{}",
                    intrinsics.width, intrinsics.height
                ),
            )));
        }
        if !u16_scale.is_valid() {
            return Err(SourceError::Recording(DatasetError::invalid(
                path,
                format!("depth unit {} mm must be positive", u16_scale.mm_per_unit),
            )));
        }
        let mut stamps = cat.stamps.get(&topic).cloned().unwrap_or_default();
        stamps.sort_by(f64::total_cmp);
        let rate_hz = rate_from_timestamps(stamps.into_iter());
        let name = path
            .file_stem()
            .map_or_else(|| "bag".to_string(), |n| n.to_string_lossy().into_owned());
        Ok(RosbagSource {
            name,
            files,
            topic,
            encoding,
            intrinsics,
            scale: u16_scale,
            rate_hz,
            messages: summary.messages,
            camera_note,
            file_index: 0,
            reader: None,
            schemas: HashMap::new(),
            depth_channel: None,
            window: Vec::with_capacity(REORDER_WINDOW + 1),
            spare: Vec::new(),
            released: 0,
            last_released_s: None,
            counts: BagCounts::default(),
            pacer: Pacer::new(pacing, rate_hz),
        })
    }

    /// Play at `pacing` from the next frame on.
    pub fn set_pacing(&mut self, pacing: Pacing) {
        self.pacer = Pacer::new(pacing, self.rate_hz);
    }

    /// The depth topic read.
    pub fn topic(&self) -> &str {
        &self.topic
    }

    /// The nominal rate: one over the median spacing of the depth stamps, Hz.
    pub fn rate_hz(&self) -> f32 {
        self.rate_hz
    }

    /// What was reordered, dropped or unreadable so far.
    pub fn counts(&self) -> BagCounts {
        self.counts
    }

    /// The next message on the depth topic, copied out of the bag, with its stamp; `None` at
    /// the end of the last file.
    fn next_depth_message(&mut self) -> Result<Option<Waiting>, DatasetError> {
        loop {
            if self.reader.is_none() {
                let Some(path) = self.files.get(self.file_index) else {
                    return Ok(None);
                };
                self.reader = Some(BagReader::open(path)?);
                self.schemas.clear();
                self.depth_channel = None;
            }
            let Some(reader) = self.reader.as_mut() else {
                continue;
            };
            let Some(item) = reader.next()? else {
                self.reader = None;
                self.file_index += 1;
                continue;
            };
            match item {
                Item::Schema { id, name } => {
                    self.schemas.insert(id, name);
                }
                Item::Channel(c) => {
                    if c.topic == self.topic
                        && self
                            .schemas
                            .get(&c.schema_id)
                            .is_some_and(|s| s == IMAGE_TYPE)
                    {
                        self.depth_channel = Some(c.id);
                    }
                }
                Item::Message {
                    channel,
                    log_time_ns,
                    payload,
                } if Some(channel) == self.depth_channel => {
                    let bytes = reader.payload(payload);
                    let Ok(image) = msg::decode_image(bytes) else {
                        self.counts.unreadable += 1;
                        continue;
                    };
                    let mut copy = self.spare.pop().unwrap_or_default();
                    copy.clear();
                    copy.extend_from_slice(bytes);
                    return Ok(Some(Waiting {
                        stamp_s: stamp_s(image.stamp, log_time_ns),
                        bytes: copy,
                    }));
                }
                Item::Message { .. } => {}
            }
        }
    }

    /// Fill the window up to [`REORDER_WINDOW`] frames past the next one; drop what comes too
    /// late or twice.
    fn top_up(&mut self) -> Result<(), DatasetError> {
        while self.window.len() <= REORDER_WINDOW {
            let Some(w) = self.next_depth_message()? else {
                return Ok(());
            };
            let too_late = self.last_released_s.is_some_and(|t| w.stamp_s < t);
            let seen = self.last_released_s == Some(w.stamp_s)
                || self.window.iter().any(|o| o.stamp_s == w.stamp_s);
            if too_late || seen {
                if seen {
                    self.counts.duplicates += 1;
                } else {
                    self.counts.late += 1;
                }
                self.spare.push(w.bytes);
                continue;
            }
            let at = self.window.partition_point(|o| o.stamp_s < w.stamp_s);
            if at < self.window.len() {
                self.counts.reordered += 1;
            }
            self.window.insert(at, w);
        }
        Ok(())
    }

    /// Write a depth message's pixels into `frame` as millimetres.
    fn convert(&self, bytes: &[u8], frame: &mut DepthFrame) -> Result<(), String> {
        let img = msg::decode_image(bytes).map_err(|e| e.to_string())?;
        let k = self.intrinsics;
        if (img.width, img.height) != (k.width, k.height) {
            return Err(format!(
                "an image of {}×{}, the camera is {}×{}",
                img.width, img.height, k.width, k.height
            ));
        }
        if DepthEncoding::parse(img.encoding) != Some(self.encoding) {
            return Err(format!("an image in `{}` in a depth stream", img.encoding));
        }
        let px = self.encoding.pixel_bytes();
        let row = k.width as usize * px;
        let step = img.step as usize;
        let needed = step * (k.height as usize - 1) + row;
        if step < row || img.data.len() < needed {
            return Err(format!(
                "{} bytes of pixels with a step of {step}; {}×{} {} needs {needed}",
                img.data.len(),
                k.width,
                k.height,
                img.encoding
            ));
        }
        let big = img.is_bigendian;
        let out = frame.depth_mm_mut();
        for (y, dst) in out.chunks_exact_mut(k.width as usize).enumerate() {
            let src = &img.data[y * step..y * step + row];
            match self.encoding {
                DepthEncoding::U16 => {
                    for (d, s) in dst.iter_mut().zip(src.chunks_exact(2)) {
                        let raw = if big {
                            u16::from_be_bytes([s[0], s[1]])
                        } else {
                            u16::from_le_bytes([s[0], s[1]])
                        };
                        *d = self.scale.to_mm(raw);
                    }
                }
                DepthEncoding::F32Metres => {
                    for (d, s) in dst.iter_mut().zip(src.chunks_exact(4)) {
                        let b = [s[0], s[1], s[2], s[3]];
                        let m = if big {
                            f32::from_be_bytes(b)
                        } else {
                            f32::from_le_bytes(b)
                        };
                        let mm = (f64::from(m) * 1000.0).round();
                        *d = if mm.is_finite() && mm > 0.0 && mm <= f64::from(u16::MAX) {
                            mm as u16
                        } else {
                            0
                        };
                    }
                }
            }
        }
        Ok(())
    }
}

impl DepthSource for RosbagSource {
    fn intrinsics(&self) -> Intrinsics {
        self.intrinsics
    }

    fn frames_hint(&self) -> Option<u64> {
        Some(self.messages)
    }

    fn nominal_rate_hz(&self) -> Option<f32> {
        Some(self.rate_hz)
    }

    fn pacing_faults(&self) -> super::PacingFaults {
        self.pacer.faults()
    }

    fn notes(&self, out: &mut Vec<String>) {
        let c = self.counts;
        out.push(format!(
            "bag {}: depth {} ({:?}), camera {}; {} frames released, {} put back in stamp \
             order, {} dropped as too late, {} as duplicates, {} missing from the stream, {} \
             unreadable",
            self.name,
            self.topic,
            self.encoding,
            self.camera_note,
            self.released,
            c.reordered,
            c.late,
            c.duplicates,
            c.missing,
            c.unreadable
        ));
    }

    /// The next frame in stamp order; no detections.
    fn fill(&mut self, frame: &mut DepthFrame) -> Result<SourceStatus, SourceError> {
        let start = Instant::now();
        let index = self.released;
        self.top_up().map_err(|source| SourceError::BadFrame {
            frame: index,
            source,
        })?;
        if self.window.is_empty() {
            return Ok(SourceStatus::EndOfStream);
        }
        let next = self.window.remove(0);
        self.released += 1;
        if let Some(last) = self.last_released_s {
            let interval = 1.0 / f64::from(self.rate_hz);
            let gap = next.stamp_s - last;
            if gap > 1.5 * interval {
                self.counts.missing += ((gap / interval).round() as u64).saturating_sub(1);
            }
        }
        self.last_released_s = Some(next.stamp_s);
        frame
            .set_intrinsics(self.intrinsics)
            .map_err(|source| SourceError::DoesNotFit {
                frame: index,
                source,
            })?;
        let converted = self.convert(&next.bytes, frame);
        self.spare.push(next.bytes);
        if let Err(why) = converted {
            self.counts.unreadable += 1;
            return Err(SourceError::BadFrame {
                frame: index,
                source: DatasetError::invalid(
                    &self.files[self.file_index.min(self.files.len() - 1)],
                    format!("{}: {why}", self.topic),
                ),
            });
        }
        Ok(release_depth_frame(
            frame,
            index,
            next.stamp_s,
            &self.name,
            start,
            &mut self.pacer,
        ))
    }
}

// ---------------------------------------------------------------------------------------------
// Writing a bag.

/// Where a written bag puts its depth and camera.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct BagTopics {
    /// `16UC1` millimetre images.
    pub depth: String,
    pub camera_info: String,
    pub frame_id: String,
}

impl Default for BagTopics {
    /// The topics of the common ROS 2 depth camera drivers' rectified depth.
    fn default() -> Self {
        BagTopics {
            depth: "/camera/depth/image_rect_raw".into(),
            camera_info: "/camera/depth/camera_info".into(),
            frame_id: "camera_depth_optical_frame".into(),
        }
    }
}

/// Writes a single-file ROS 2 bag (MCAP, `ros2` profile, uncompressed chunks): per frame a
/// `16UC1` depth image and its `CameraInfo`, stamped and logged at the frame's time.
pub struct RosbagWriter {
    path: PathBuf,
    writer: mcap::Writer<std::io::BufWriter<File>>,
    intrinsics: Intrinsics,
    topics: BagTopics,
    depth_channel: u16,
    info_channel: u16,
    frames: u32,
    cdr: Vec<u8>,
    pixels: Vec<u8>,
}

impl RosbagWriter {
    /// Start a bag at `path` (a new file).
    ///
    /// # Errors
    /// `Invalid` when `path` exists; `Io` when it cannot be created.
    pub fn create(
        path: &Path,
        intrinsics: Intrinsics,
        topics: BagTopics,
    ) -> Result<Self, DatasetError> {
        if path.exists() {
            return Err(DatasetError::invalid(
                path,
                "a file is already there; remove it or write elsewhere",
            ));
        }
        let bad = |e: mcap::McapError| DatasetError::invalid(path, format!("MCAP writer: {e}"));
        let file = File::create(path).map_err(|e| DatasetError::io(path, e, "ROS 2 bag"))?;
        let mut writer = mcap::WriteOptions::new()
            .compression(None)
            .profile("ros2")
            .library(concat!("icaps ", env!("CARGO_PKG_VERSION")))
            .create(std::io::BufWriter::new(file))
            .map_err(bad)?;
        let image = writer
            .add_schema(
                ros2::IMAGE.name,
                "ros2msg",
                ros2::IMAGE.definition.as_bytes(),
            )
            .map_err(bad)?;
        let info = writer
            .add_schema(
                ros2::CAMERA_INFO.name,
                "ros2msg",
                ros2::CAMERA_INFO.definition.as_bytes(),
            )
            .map_err(bad)?;
        let none = BTreeMap::new();
        let depth_channel = writer
            .add_channel(image, &topics.depth, "cdr", &none)
            .map_err(bad)?;
        let info_channel = writer
            .add_channel(info, &topics.camera_info, "cdr", &none)
            .map_err(bad)?;
        Ok(RosbagWriter {
            path: path.to_path_buf(),
            writer,
            intrinsics,
            topics,
            depth_channel,
            info_channel,
            frames: 0,
            cdr: Vec::new(),
            pixels: Vec::new(),
        })
    }

    /// Write one frame: depth in millimetres (row-major, the camera's size) at `timestamp_s`
    /// (seconds, at least 0).
    ///
    /// # Errors
    /// `Invalid` for a wrong pixel count or a time outside what a ROS 2 stamp holds; `Io`.
    pub fn write_frame(&mut self, timestamp_s: f64, depth_mm: &[u16]) -> Result<(), DatasetError> {
        let k = self.intrinsics;
        if depth_mm.len() != k.pixel_count() {
            return Err(DatasetError::invalid(
                &self.path,
                format!(
                    "{} pixels, the camera is {}×{}",
                    depth_mm.len(),
                    k.width,
                    k.height
                ),
            ));
        }
        let stamp = RosTime::from_seconds(timestamp_s)
            .filter(|t| t.sec >= 0)
            .ok_or_else(|| {
                DatasetError::invalid(
                    &self.path,
                    format!("time {timestamp_s} s is no ROS 2 stamp"),
                )
            })?;
        let log_time =
            u64::try_from(stamp.sec).unwrap_or(0) * 1_000_000_000 + u64::from(stamp.nanosec);
        self.pixels.clear();
        self.pixels
            .extend(depth_mm.iter().flat_map(|d| d.to_le_bytes()));
        msg::encode_image(
            &msg::Image {
                stamp,
                frame_id: &self.topics.frame_id,
                height: k.height,
                width: k.width,
                encoding: "16UC1",
                is_bigendian: false,
                step: k.width * 2,
                data: &self.pixels,
            },
            &mut self.cdr,
        );
        self.put(self.depth_channel, log_time)?;
        let intrinsics = [k.fx, k.fy, k.cx, k.cy].map(f64::from);
        msg::encode_pinhole_camera_info(
            stamp,
            &self.topics.frame_id,
            k.width,
            k.height,
            intrinsics,
            &mut self.cdr,
        );
        self.put(self.info_channel, log_time)?;
        self.frames += 1;
        Ok(())
    }

    fn put(&mut self, channel_id: u16, log_time: u64) -> Result<(), DatasetError> {
        let header = mcap::records::MessageHeader {
            channel_id,
            sequence: self.frames,
            log_time,
            publish_time: log_time,
        };
        self.writer
            .write_to_known_channel(&header, &self.cdr)
            .map_err(|e| DatasetError::invalid(&self.path, format!("MCAP writer: {e}")))
    }

    /// Write the summary and close the file. Returns the frames written.
    ///
    /// # Errors
    /// `Invalid` when the writer fails (it says why).
    pub fn finish(mut self) -> Result<u32, DatasetError> {
        self.writer
            .finish()
            .map_err(|e| DatasetError::invalid(&self.path, format!("MCAP writer: {e}")))?;
        let file = self.writer.into_inner();
        let file = file
            .into_inner()
            .map_err(|e| DatasetError::io(&self.path, e.into_error(), "ROS 2 bag"))?;
        file.sync_all()
            .map_err(|e| DatasetError::io(&self.path, e, "ROS 2 bag"))?;
        Ok(self.frames)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A zstd frame of one raw block holding `payload` (at most 255 bytes): magic, a
    /// single-segment header with a 1-byte content size, the last block's header, the bytes.
    fn raw_zstd_frame(payload: &[u8]) -> Vec<u8> {
        let mut f = vec![0x28, 0xb5, 0x2f, 0xfd, 0x20, payload.len() as u8];
        let block = 1 | ((payload.len() as u32) << 3);
        f.extend_from_slice(&block.to_le_bytes()[..3]);
        f.extend_from_slice(payload);
        f
    }

    fn chunk_header(uncompressed_size: u64, compression: &str) -> mcap::records::ChunkHeader {
        mcap::records::ChunkHeader {
            message_start_time: 0,
            message_end_time: 0,
            uncompressed_size,
            uncompressed_crc: 0,
            compression: compression.to_string(),
            compressed_size: 0,
        }
    }

    /// A record that claims 100 MiB in a file of a few bytes is refused without reading room
    /// for it: the reader is fed at most [`READ_BYTES`] at a time, so its buffer holds what
    /// the file has (it took the claimed length at once, and libFuzzer's `ros_bag` target ran
    /// out of memory on such a bag).
    #[test]
    fn a_record_that_claims_more_than_the_file_holds_reads_no_room_for_it() {
        let dir = std::env::temp_dir().join(format!("icaps-bag-claim-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("claims.mcap");
        let mut bytes = b"\x89MCAP0\r\n".to_vec();
        // Header record: profile "ros2", library "x".
        let header = [&4u32.to_le_bytes()[..], b"ros2", &1u32.to_le_bytes(), b"x"].concat();
        bytes.push(0x01);
        bytes.extend_from_slice(&(header.len() as u64).to_le_bytes());
        bytes.extend_from_slice(&header);
        // A message record that says 100 MiB follow; ten bytes do.
        bytes.push(0x05);
        bytes.extend_from_slice(&(100u64 << 20).to_le_bytes());
        bytes.extend_from_slice(&[0; 10]);
        std::fs::write(&path, &bytes).unwrap();
        let peak = crate::pipeline::telemetry::peak_rss_mib;
        let before = peak();
        let opened = RosbagSource::open(
            &path,
            None,
            None,
            DepthScale::MILLIMETRES,
            Pacing::AsFastAsPossible,
        );
        let grown = peak().zip(before).map(|(a, b)| a - b);
        assert!(opened.is_err(), "a bag of one cut record opened");
        assert!(
            grown.is_none_or(|mib| mib < 50.0),
            "peak memory grew by {grown:?} MiB reading a {}-byte file",
            bytes.len()
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }

    /// The lengths inside chunk, schema and channel records are checked against the record
    /// before the `mcap` crate parses it (it reserves what a length says first): good records
    /// pass, a string, map or byte field longer than its record is refused.
    #[test]
    fn field_lengths_longer_than_their_record_are_refused_before_parsing() {
        let string = |s: &str| [&(s.len() as u32).to_le_bytes()[..], s.as_bytes()].concat();
        let records = [1u8, 2, 3];
        let chunk = [
            &[0u8; 28][..],
            &string("zstd"),
            &(records.len() as u64).to_le_bytes(),
            &records,
        ]
        .concat();
        check_field_lengths(op::CHUNK, &chunk).unwrap();
        let mut bad = chunk.clone();
        bad[28..32].copy_from_slice(&2_073_590_163u32.to_le_bytes());
        let e = check_field_lengths(op::CHUNK, &bad).unwrap_err();
        assert!(
            e.contains("compression name claims 2073590163 bytes"),
            "{e}"
        );
        let mut bad = chunk.clone();
        let at = chunk.len() - records.len() - 8;
        bad[at..at + 8].copy_from_slice(&u64::MAX.to_le_bytes());
        assert!(check_field_lengths(op::CHUNK, &bad).is_err());
        let map = [string("k"), string("v")].concat();
        let channel = [
            &[1u8, 0, 1, 0][..],
            &string("/depth"),
            &string("cdr"),
            &(map.len() as u32).to_le_bytes(),
            &map,
        ]
        .concat();
        check_field_lengths(op::CHANNEL, &channel).unwrap();
        let mut bad = channel.clone();
        let at = channel.len() - map.len() + 4 + 1;
        bad[at..at + 4].copy_from_slice(&1_000_000u32.to_le_bytes());
        assert!(check_field_lengths(op::CHANNEL, &bad).is_err());
        let schema = [
            &[1u8, 0][..],
            &string("sensor_msgs/msg/Image"),
            &string("ros2msg"),
            &string("uint32 height"),
        ]
        .concat();
        check_field_lengths(op::SCHEMA, &schema).unwrap();
        assert!(check_field_lengths(op::SCHEMA, &schema[..schema.len() - 1]).is_err());
    }

    /// What a chunk's header claims allocates nothing: the output grows with what
    /// decompresses (a 14-byte chunk that claimed 100 MiB made the reader allocate and zero
    /// 100 MiB before it found 5 bytes; libFuzzer's `ros_bag` target found it), and a chunk
    /// that decompresses to more than it claims is refused as soon as it does.
    #[test]
    fn a_chunk_header_that_claims_a_huge_size_allocates_nothing_for_it() {
        let mut zstd = ruzstd::decoding::FrameDecoder::new();
        let mut out = Vec::new();
        let frame = raw_zstd_frame(b"hello");
        decompress_chunk(&chunk_header(5, "zstd"), &frame, &mut out, &mut zstd).unwrap();
        assert_eq!(out, b"hello");
        let e = decompress_chunk(
            &chunk_header(100 << 20, "zstd"),
            &frame,
            &mut out,
            &mut zstd,
        )
        .unwrap_err();
        assert!(e.contains("decompresses to 5 bytes"), "{e}");
        assert!(
            out.capacity() < 1 << 20,
            "{} bytes allocated",
            out.capacity()
        );
        let e =
            decompress_chunk(&chunk_header(3, "zstd"), &frame, &mut out, &mut zstd).unwrap_err();
        assert!(e.contains("more than the 3 bytes"), "{e}");
        let e = decompress_chunk(&chunk_header(1 << 40, "zstd"), &frame, &mut out, &mut zstd)
            .unwrap_err();
        assert!(e.contains("at most"), "{e}");
        let lz4 = {
            let mut w = lz4_flex::frame::FrameEncoder::new(Vec::new());
            std::io::Write::write_all(&mut w, b"hello").unwrap();
            w.finish().unwrap()
        };
        let e = decompress_chunk(&chunk_header(100 << 20, "lz4"), &lz4, &mut out, &mut zstd)
            .unwrap_err();
        assert!(e.contains("decompresses to 5 bytes"), "{e}");
        assert!(
            out.capacity() < 1 << 20,
            "{} bytes allocated",
            out.capacity()
        );
        decompress_chunk(&chunk_header(5, "lz4"), &lz4, &mut out, &mut zstd).unwrap();
        assert_eq!(out, b"hello");
    }

    /// The bags `scripts/make_ros2_bags.py` wrote with `rosbags` and `mcap-ros2-support`.
    fn fixture(name: &str) -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("tests/fixtures/ros2")
            .join(name)
    }

    const WIDTH: u32 = 32;
    const HEIGHT: u32 = 24;
    const T0_S: f64 = 1_700_000_000.0;

    /// `depth_mm` of `scripts/make_ros2_bags.py`.
    fn depth_mm(frame: u32, x: u32, y: u32) -> u16 {
        if x == y {
            0
        } else {
            (600 + 10 * frame + 3 * x + 7 * y) as u16
        }
    }

    fn open(name: &str) -> RosbagSource {
        RosbagSource::open(
            &fixture(name),
            None,
            None,
            DepthScale::MILLIMETRES,
            Pacing::AsFastAsPossible,
        )
        .unwrap()
    }

    /// Every frame of a source: its stamp's frame number (30 Hz from `T0_S`) and whether every
    /// pixel is that frame's.
    fn replay(source: &mut RosbagSource) -> Vec<u32> {
        let mut frame = DepthFrame::new(WIDTH, HEIGHT);
        let mut seen = Vec::new();
        while source.fill(&mut frame).unwrap() == SourceStatus::Frame {
            let n = ((frame.timestamp_s - T0_S) * 30.0).round() as u32;
            for y in 0..HEIGHT {
                for x in 0..WIDTH {
                    let got = frame.depth_mm()[(y * WIDTH + x) as usize];
                    assert_eq!(got, depth_mm(n, x, y), "frame {n} pixel ({x}, {y})");
                }
            }
            assert_eq!(frame.index, seen.len() as u64);
            assert!(frame.detections.is_empty());
            seen.push(n);
        }
        seen
    }

    #[test]
    fn bags_of_independent_writers_replay_pixel_for_pixel() {
        for name in [
            "rosbags_16uc1",
            "rosbags_16uc1/rosbags_16uc1.mcap",
            "mcap_zstd_32fc1.mcap",
            "mcap_lz4_16uc1.mcap",
        ] {
            let mut s = open(name);
            assert_eq!(s.topic(), "/camera/depth/image_rect_raw", "{name}");
            let k = s.intrinsics();
            assert_eq!(
                (k.fx, k.fy, k.cx, k.cy, k.width, k.height),
                (30.0, 31.0, 15.5, 11.5, WIDTH, HEIGHT),
                "{name}"
            );
            assert!((s.rate_hz() - 30.0).abs() < 0.01, "{name}: {}", s.rate_hz());
            assert_eq!(s.frames_hint(), Some(12));
            assert_eq!(replay(&mut s), (0..12).collect::<Vec<_>>(), "{name}");
            assert_eq!(s.counts(), BagCounts::default(), "{name}");
        }
    }

    #[test]
    fn dropped_reordered_and_repeated_frames_are_put_right_and_counted() {
        let mut s = open("mcap_dropped_reordered.mcap");
        // Logged 0 1 2 3 5 7 6 8 9 9 10 11: released in stamp order, the repeat dropped.
        assert_eq!(replay(&mut s), vec![0, 1, 2, 3, 5, 6, 7, 8, 9, 10, 11]);
        let c = s.counts();
        assert_eq!(
            c,
            BagCounts {
                reordered: 1,
                late: 0,
                duplicates: 1,
                missing: 1,
                unreadable: 0
            }
        );
        let mut notes = Vec::new();
        s.notes(&mut notes);
        assert!(notes[0].contains("1 put back in stamp order"), "{notes:?}");
        assert!(notes[0].contains("1 missing"), "{notes:?}");
    }

    #[test]
    fn topics_and_cameras_are_chosen_or_refused_with_the_reason() {
        let bag = fixture("rosbags_16uc1");
        let err = |topic: Option<&str>| match RosbagSource::open(
            &bag,
            topic,
            None,
            DepthScale::MILLIMETRES,
            Pacing::AsFastAsPossible,
        ) {
            Ok(_) => panic!("{topic:?} opened"),
            Err(e) => e.to_string(),
        };
        let e = err(Some("/camera/color/image_raw"));
        assert!(e.contains("is not depth images"), "{e}");
        assert!(e.contains("rgb8 32×24"), "the topics are listed: {e}");
        let e = err(Some("/nothing"));
        assert!(e.contains("has no topic /nothing"), "{e}");
        // A camera file replaces the bag's; one of another size is refused.
        let k = Intrinsics {
            fx: 40.0,
            fy: 40.0,
            cx: 16.0,
            cy: 12.0,
            width: WIDTH,
            height: HEIGHT,
        };
        let s = RosbagSource::open(
            &bag,
            None,
            Some(k),
            DepthScale::MILLIMETRES,
            Pacing::AsFastAsPossible,
        )
        .unwrap();
        assert_eq!(s.intrinsics(), k);
        let small = Intrinsics { width: 16, ..k };
        let e = RosbagSource::open(
            &bag,
            None,
            Some(small),
            DepthScale::MILLIMETRES,
            Pacing::AsFastAsPossible,
        )
        .err()
        .unwrap()
        .to_string();
        assert!(
            e.contains("32×24, the camera (the camera file given) is 16×24"),
            "{e}"
        );
    }

    #[test]
    fn a_bag_written_here_reads_back_and_corrupt_bags_are_refused() {
        let dir = std::env::temp_dir().join(format!("icaps_rosbag_{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("written.mcap");
        let _ = std::fs::remove_file(&path);
        let k = Intrinsics {
            fx: 30.0,
            fy: 31.0,
            cx: 15.5,
            cy: 11.5,
            width: WIDTH,
            height: HEIGHT,
        };
        let mut w = RosbagWriter::create(&path, k, BagTopics::default()).unwrap();
        for n in 0..5u32 {
            let depth: Vec<u16> = (0..HEIGHT)
                .flat_map(|y| (0..WIDTH).map(move |x| depth_mm(n, x, y)))
                .collect();
            w.write_frame(T0_S + f64::from(n) / 30.0, &depth).unwrap();
        }
        assert_eq!(w.finish().unwrap(), 5);
        assert!(RosbagWriter::create(&path, k, BagTopics::default()).is_err());
        let mut s = RosbagSource::open(
            &path,
            None,
            None,
            DepthScale::MILLIMETRES,
            Pacing::AsFastAsPossible,
        )
        .unwrap();
        assert_eq!(s.intrinsics(), k);
        assert_eq!(replay(&mut s), vec![0, 1, 2, 3, 4]);

        // Truncated, a flipped byte inside a compressed chunk, not a bag at all: refused with
        // the file's name, never a panic.
        let bytes = std::fs::read(fixture("mcap_zstd_32fc1.mcap")).unwrap();
        let cut = dir.join("cut.mcap");
        std::fs::write(&cut, &bytes[..bytes.len() / 2]).unwrap();
        let flipped = dir.join("flipped.mcap");
        let mut f = bytes.clone();
        f[bytes.len() / 3] ^= 0x55;
        std::fs::write(&flipped, &f).unwrap();
        let text = dir.join("text.mcap");
        std::fs::write(&text, b"not a bag").unwrap();
        for bad in [&cut, &flipped, &text] {
            let opened = RosbagSource::open(
                bad,
                None,
                None,
                DepthScale::MILLIMETRES,
                Pacing::AsFastAsPossible,
            );
            let Err(e) = opened else {
                panic!("{} opened", bad.display());
            };
            let e = e.to_string();
            assert!(e.contains(&*bad.to_string_lossy()), "{e}");
        }
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn the_file_list_of_a_rosbag2_folder_is_read() {
        let yaml = "rosbag2_bagfile_information:\n  relative_file_paths:\n  - a_0.mcap\n  - 'a_1.mcap'\n  starting_time:\n";
        assert_eq!(listed_files(yaml), vec!["a_0.mcap", "a_1.mcap"]);
        assert!(listed_files("version: 9\n").is_empty());
    }
}
