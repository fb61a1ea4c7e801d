//! Which source to open, from a command-line string: [`SourceSpec`], with the options that go
//! beside it ([`SourceOptions`]: camera file, depth unit, rate, BOP categories, pacing).
//!
//! | form                 | source                                                             |
//! |----------------------|--------------------------------------------------------------------|
//! | `synthetic[:SEED]`   | the live synthetic world: the first scene of the `synth275` suite   |
//! |                      | (3 targets, clutter, noise) with that seed (default 275)            |
//! | `dataset:DIR[#SCENE]`| a dataset in our layout ([`crate::source::ReplaySource`]); SCENE may be     |
//! |                      | left out when there is only one                                     |
//! | `tum:DIR`            | a TUM RGB-D style folder ([`crate::source::TumSource`])                     |
//! | `bop:DIR[#SCENE]`    | a BOP scene: DIR itself, or DIR/SCENE (`3` means `000003`)          |
//! | `raw:FILE`           | a raw little-endian u16 dump ([`crate::source::RawSource`])                 |
//! | `mcap:BAG[#TOPIC]`   | a ROS 2 bag, a `.mcap` file or a rosbag2 folder: TOPIC's depth      |
//! |                      | images, or the bag's only depth topic ([`crate::source::RosbagSource`])     |
//!
//! `tum:` and `raw:` need a camera: [`SourceOptions::camera`], or else a `camera.toml` in the
//! recording's folder (what `icaps export` writes). The depth unit is TUM's 0.2 mm (5000 per
//! metre) for `tum:`, the camera file's for `raw:`, BOP's per-frame `depth_scale` for `bop:`;
//! [`SourceOptions::depth_unit_mm`] overrides the first two. `mcap:` takes its camera from the
//! bag's `CameraInfo` unless a camera file is given, and 16-bit depth in millimetres (REP 118)
//! unless a depth unit is.

use crate::Error;
use crate::dataset::Dataset;
use crate::source::bop::{BopCategoryMap, BopDetections, BopSource};
use crate::source::camera::CameraConfig;
use crate::source::raw::{RawFormat, RawSource};
use crate::source::recorded::{DepthScale, FALLBACK_RATE_HZ};
use crate::source::tum::{TUM_UNITS_PER_M, TumSource};
use crate::source::{DepthSource, Pacing, ReplaySource, RosbagSource};
use std::path::{Path, PathBuf};
use std::str::FromStr;

/// The forms [`SourceSpec`] accepts, for messages.
pub const ACCEPTED_FORMS: &str = "synthetic[:SEED], dataset:DIR[#SCENE], tum:DIR, bop:DIR[#SCENE], raw:FILE, \
     mcap:BAG[#TOPIC], v4l:/dev/videoN|NAME, openni:[URI|FILE.oni]";

/// A depth source named on the command line.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum SourceSpec {
    /// The live synthetic world; `None`: the suite's own seed.
    Synthetic { seed: Option<u64> },
    /// A dataset in our layout.
    Dataset {
        root: PathBuf,
        scene: Option<String>,
    },
    /// A TUM RGB-D style folder.
    Tum { dir: PathBuf },
    /// A BOP scene folder (`dir` itself, or `dir/scene`).
    Bop { dir: PathBuf, scene: Option<String> },
    /// A raw depth dump.
    Raw { file: PathBuf },
    /// A ROS 2 bag (a `.mcap` file or a rosbag2 folder) and its depth topic, if named.
    Mcap { bag: PathBuf, topic: Option<String> },
    /// A live camera: `v4l:/dev/video2`, `v4l:NAME`, `openni:`, `openni:URI` or
    /// `openni:FILE.oni` (features `v4l`, `openni`); the whole spec as written.
    Live { spec: String },
}

/// A string that is not a [`SourceSpec`].
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("source `{spec}`: {reason}; accepted forms: {ACCEPTED_FORMS}")]
pub struct SpecError {
    pub spec: String,
    pub reason: String,
}

impl From<SpecError> for Error {
    fn from(e: SpecError) -> Self {
        Error::Usage(e.to_string())
    }
}

impl FromStr for SourceSpec {
    type Err = SpecError;

    fn from_str(s: &str) -> Result<Self, SpecError> {
        let bad = |reason: &str| SpecError {
            spec: s.to_string(),
            reason: reason.to_string(),
        };
        let (scheme, rest) = s.split_once(':').unwrap_or((s, ""));
        let path = |p: &str| {
            if p.is_empty() {
                Err(bad("the path is empty"))
            } else {
                Ok(PathBuf::from(p))
            }
        };
        // `PATH#PART`: a dataset's or BOP recording's scene, a bag's topic.
        let with_part = |rest: &str, part: &str| -> Result<(PathBuf, Option<String>), SpecError> {
            match rest.rsplit_once('#') {
                Some((_, "")) => Err(bad(&format!("the {part} after `#` is empty"))),
                Some((dir, scene)) => Ok((path(dir)?, Some(scene.to_string()))),
                None => Ok((path(rest)?, None)),
            }
        };
        match scheme {
            "synthetic" if !s.contains(':') => Ok(SourceSpec::Synthetic { seed: None }),
            "synthetic" => rest
                .parse()
                .map(|seed| SourceSpec::Synthetic { seed: Some(seed) })
                .map_err(|_| bad("the seed is not an unsigned integer")),
            "dataset" => {
                let (root, scene) = with_part(rest, "scene")?;
                Ok(SourceSpec::Dataset { root, scene })
            }
            "tum" => Ok(SourceSpec::Tum { dir: path(rest)? }),
            "bop" => {
                let (dir, scene) = with_part(rest, "scene")?;
                Ok(SourceSpec::Bop { dir, scene })
            }
            "raw" => Ok(SourceSpec::Raw { file: path(rest)? }),
            "mcap" => {
                let (bag, topic) = with_part(rest, "topic")?;
                // Topics are fully qualified in a bag; `#camera/depth` means `/camera/depth`.
                let topic = topic.map(|t| {
                    if t.starts_with('/') {
                        t
                    } else {
                        format!("/{t}")
                    }
                });
                Ok(SourceSpec::Mcap { bag, topic })
            }
            "v4l" if rest.is_empty() => Err(bad("name the device: v4l:/dev/videoN or v4l:NAME")),
            "v4l" | "openni" => Ok(SourceSpec::Live {
                spec: s.to_string(),
            }),
            other => Err(bad(&format!("unknown kind `{other}`"))),
        }
    }
}

impl SourceSpec {
    /// Parse a spec whose path need not be UTF-8 (a command-line argument as the OS gives it):
    /// the kind, and a dataset's or BOP recording's scene, must be text; the path is kept
    /// byte for byte.
    ///
    /// # Errors
    /// As [`FromStr`], and for a kind or scene that is not UTF-8, or a path that is not UTF-8
    /// on a system whose paths are not bytes.
    pub fn from_os_str(s: &std::ffi::OsStr) -> Result<Self, SpecError> {
        if let Some(text) = s.to_str() {
            return text.parse();
        }
        let bad = |reason: &str| SpecError {
            spec: s.to_string_lossy().into_owned(),
            reason: reason.to_string(),
        };
        #[cfg(unix)]
        {
            use std::os::unix::ffi::OsStrExt;
            let bytes = s.as_bytes();
            let colon = bytes.iter().position(|&b| b == b':');
            let (scheme, rest) = match colon {
                Some(at) => (&bytes[..at], &bytes[at + 1..]),
                None => return Err(bad("the kind is not UTF-8")),
            };
            let scheme = std::str::from_utf8(scheme).map_err(|_| bad("the kind is not UTF-8"))?;
            let (path, scene) = match scheme {
                "dataset" | "bop" | "mcap" => match rest.iter().rposition(|&b| b == b'#') {
                    Some(at) => (&rest[..at], &rest[at..]),
                    None => (rest, &rest[rest.len()..]),
                },
                "tum" | "raw" => (rest, &rest[rest.len()..]),
                _ => return Err(bad("only a recording's path may be other than UTF-8")),
            };
            let scene = std::str::from_utf8(scene).map_err(|_| bad("the scene is not UTF-8"))?;
            // The spec's own checks, on a stand-in path; then the path itself.
            let mut spec: SourceSpec = format!("{scheme}:_{scene}").parse()?;
            let real = PathBuf::from(std::ffi::OsStr::from_bytes(path));
            match &mut spec {
                SourceSpec::Dataset { root: p, .. }
                | SourceSpec::Bop { dir: p, .. }
                | SourceSpec::Tum { dir: p }
                | SourceSpec::Raw { file: p }
                | SourceSpec::Mcap { bag: p, .. } => *p = real,
                SourceSpec::Synthetic { .. } | SourceSpec::Live { .. } => {}
            }
            Ok(spec)
        }
        #[cfg(not(unix))]
        Err(bad("the spec is not valid Unicode"))
    }
}

impl std::fmt::Display for SourceSpec {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let scene = |s: &Option<String>| s.as_ref().map_or(String::new(), |s| format!("#{s}"));
        match self {
            SourceSpec::Synthetic { seed: None } => write!(f, "synthetic"),
            SourceSpec::Synthetic { seed: Some(s) } => write!(f, "synthetic:{s}"),
            SourceSpec::Dataset { root, scene: s } => {
                write!(f, "dataset:{}{}", root.display(), scene(s))
            }
            SourceSpec::Tum { dir } => write!(f, "tum:{}", dir.display()),
            SourceSpec::Bop { dir, scene: s } => write!(f, "bop:{}{}", dir.display(), scene(s)),
            SourceSpec::Raw { file } => write!(f, "raw:{}", file.display()),
            SourceSpec::Mcap { bag, topic: t } => write!(f, "mcap:{}{}", bag.display(), scene(t)),
            SourceSpec::Live { spec } => f.write_str(spec),
        }
    }
}

/// How fast a stream plays.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Playback {
    /// Every frame as soon as it is read (offline evaluation).
    AsFastAsPossible,
    /// At the recorded rate times `speed` (1: real time, as a live sensor).
    Recorded { speed: f32 },
}

impl Playback {
    /// The [`Pacing`] for a stream recorded at `rate_hz`.
    pub fn pacing(self, rate_hz: f32) -> Pacing {
        match self {
            Playback::AsFastAsPossible => Pacing::AsFastAsPossible,
            Playback::Recorded { speed } => Pacing::Recorded {
                fps: rate_hz * speed,
            },
        }
    }
}

/// What goes beside a [`SourceSpec`]. Every field has a default ([`SourceOptions::default`]).
#[derive(Debug, Clone, PartialEq)]
pub struct SourceOptions {
    /// Camera file (`firmware_config/cameras/*.toml` format) for `tum:` and `raw:` (default the
    /// recording folder's `camera.toml`), replacing the bag's `CameraInfo` for `mcap:`.
    pub camera: Option<PathBuf>,
    /// Millimetres per raw depth unit, overriding TUM's 0.2, the camera file's (`raw:`) or the
    /// 1 mm of a bag's 16-bit images (`mcap:`).
    pub depth_unit_mm: Option<f64>,
    /// Rate of `bop:` and `raw:` streams, which record no time, Hz (default 30).
    pub rate_hz: Option<f32>,
    /// `bop:` detections from the visible masks of the objects this maps to categories;
    /// `None`: frames carry no detections.
    pub bop_categories: Option<BopCategoryMap>,
    /// Frames of the `synthetic` scene (default the suite's 300).
    pub synthetic_frames: Option<u32>,
    pub playback: Playback,
    /// Rate and failure policy of a live camera (`[device]` of the tracker config).
    pub device: crate::source::device::DeviceConfig,
}

impl Default for SourceOptions {
    fn default() -> Self {
        SourceOptions {
            camera: None,
            depth_unit_mm: None,
            rate_hz: None,
            bop_categories: None,
            synthetic_frames: None,
            playback: Playback::AsFastAsPossible,
            device: crate::source::device::DeviceConfig::default(),
        }
    }
}

impl SourceSpec {
    /// Open the source.
    ///
    /// # Errors
    /// [`Error::Usage`] (listing the accepted forms) for a path that does not exist, a dataset
    /// scene that is not there or not given where there are several, or a `tum:`/`raw:` stream
    /// without a camera; [`Error::Config`] for a camera file that does not load; a
    /// [`Error::Source`] or [`Error::Dataset`] error naming the file for a recording that
    /// cannot be used.
    pub fn open(&self, opts: &SourceOptions) -> crate::Result<Box<dyn DepthSource>> {
        let rate = opts.rate_hz.unwrap_or(FALLBACK_RATE_HZ);
        match self {
            #[cfg(not(feature = "world"))]
            SourceSpec::Synthetic { .. } => Err(Error::Usage(
                "`synthetic` needs the synthetic world, which this build leaves out (build with \
                 the default `world` feature)"
                    .into(),
            )),
            #[cfg(feature = "world")]
            SourceSpec::Synthetic { seed } => {
                use crate::world::suite::SuiteSpec;
                let mut suite = SuiteSpec::named("synth275")
                    .ok_or_else(|| Error::Usage("the synth275 suite is missing".into()))?;
                suite.scenes = 1;
                if let Some(s) = seed {
                    suite.seed = *s;
                }
                if let Some(n) = opts.synthetic_frames {
                    suite.frames_per_scene = n.max(1);
                }
                let scene = suite
                    .scene_specs()
                    .into_iter()
                    .next()
                    .ok_or_else(|| Error::Usage("the synth275 suite has no scene".into()))?;
                let pacing = opts.playback.pacing(scene.rate_hz);
                Ok(Box::new(crate::source::SyntheticSource::new(
                    &format!("synthetic_{}", suite.seed),
                    scene,
                    pacing,
                )?))
            }
            SourceSpec::Dataset { root, scene } => {
                self.must_exist(root)?;
                let ds = Dataset::open(root)?;
                let names: Vec<&str> = ds.scenes().iter().map(|s| s.name.as_str()).collect();
                let scene = match (scene, names.as_slice()) {
                    (Some(s), _) => s.clone(),
                    (None, [only]) => only.to_string(),
                    (None, _) => {
                        return Err(Error::Usage(format!(
                            "source `{self}`: name the scene as `dataset:DIR#SCENE`, one of: {}",
                            names.join(", ")
                        )));
                    }
                };
                let pacing = opts.playback.pacing(ds.info().rate_hz);
                Ok(Box::new(ReplaySource::new(ds, &scene, pacing)?))
            }
            SourceSpec::Tum { dir } => {
                self.must_exist(dir)?;
                let camera = self.camera(opts, dir)?;
                let scale = opts
                    .depth_unit_mm
                    .map_or(DepthScale::per_metre(TUM_UNITS_PER_M), |mm| DepthScale {
                        mm_per_unit: mm,
                    });
                let mut source =
                    TumSource::open(dir, camera.intrinsics, scale, Pacing::AsFastAsPossible)?;
                // The nominal rate is known once the list is read.
                source.set_pacing(opts.playback.pacing(source.rate_hz()));
                Ok(Box::new(source))
            }
            SourceSpec::Mcap { bag, topic } => {
                self.must_exist(bag)?;
                let camera = match &opts.camera {
                    Some(p) => Some(CameraConfig::load(p)?.intrinsics),
                    None => None,
                };
                let scale = DepthScale {
                    mm_per_unit: opts.depth_unit_mm.unwrap_or(1.0),
                };
                let mut source = RosbagSource::open(
                    bag,
                    topic.as_deref(),
                    camera,
                    scale,
                    Pacing::AsFastAsPossible,
                )?;
                source.set_pacing(opts.playback.pacing(source.rate_hz()));
                Ok(Box::new(source))
            }
            SourceSpec::Bop { dir, scene } => {
                let dir = match scene {
                    Some(s) => dir.join(bop_scene_folder(s)),
                    None => dir.clone(),
                };
                self.must_exist(&dir)?;
                let detections = opts
                    .bop_categories
                    .clone()
                    .map_or(BopDetections::None, BopDetections::FromMasks);
                let pacing = opts.playback.pacing(rate);
                Ok(Box::new(BopSource::open(dir, &detections, rate, pacing)?))
            }
            SourceSpec::Live { spec } => {
                let camera = match &opts.camera {
                    Some(path) => CameraConfig::load(path)?,
                    None => {
                        return Err(Error::Usage(format!(
                            "source `{spec}` needs its camera's intrinsics: --camera \
                             firmware_config/cameras/NAME.toml (or a calibration of your own)"
                        )));
                    }
                };
                Ok(crate::source::open_live(spec, camera, &opts.device)?)
            }
            SourceSpec::Raw { file } => {
                self.must_exist(file)?;
                let folder = file.parent().unwrap_or(Path::new("."));
                let camera = self.camera(opts, folder)?;
                let scale = DepthScale {
                    mm_per_unit: opts
                        .depth_unit_mm
                        // In f32 first: 0.001 m · 1000 is exactly 1 there (the mm fast path).
                        .unwrap_or(f64::from(camera.depth_unit_m * 1000.0)),
                };
                let format = RawFormat {
                    intrinsics: camera.intrinsics,
                    scale,
                    rate_hz: rate,
                };
                let pacing = opts.playback.pacing(rate);
                Ok(Box::new(RawSource::open(file, format, pacing)?))
            }
        }
    }

    fn must_exist(&self, path: &Path) -> crate::Result<()> {
        if path.exists() {
            Ok(())
        } else {
            Err(Error::Usage(format!(
                "source `{self}`: {} does not exist; accepted forms: {ACCEPTED_FORMS}",
                path.display()
            )))
        }
    }

    /// The camera file of `opts`, or else `folder/camera.toml`.
    fn camera(&self, opts: &SourceOptions, folder: &Path) -> crate::Result<CameraConfig> {
        let beside = folder.join("camera.toml");
        let path = match &opts.camera {
            Some(p) => p.clone(),
            None if beside.is_file() => beside,
            None => {
                return Err(Error::Usage(format!(
                    "source `{self}` needs a camera: give a camera file (e.g. \
                     firmware_config/cameras/tum_freiburg1.toml) or put one at {}",
                    beside.display()
                )));
            }
        };
        Ok(CameraConfig::load(&path)?)
    }
}

/// A BOP scene folder name: a number is zero-padded to 6 digits (`3` → `000003`).
fn bop_scene_folder(scene: &str) -> String {
    match scene.parse::<u32>() {
        Ok(n) => format!("{n:06}"),
        Err(_) => scene.to_string(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::frame::DepthFrame;
    use crate::source::{SourceStatus, test_data};

    #[test]
    fn every_form_parses_and_prints_back() {
        let p = PathBuf::from;
        for (text, spec) in [
            ("synthetic", SourceSpec::Synthetic { seed: None }),
            ("synthetic:42", SourceSpec::Synthetic { seed: Some(42) }),
            (
                "dataset:out/smoke",
                SourceSpec::Dataset {
                    root: p("out/smoke"),
                    scene: None,
                },
            ),
            (
                "dataset:out/smoke#scene_2",
                SourceSpec::Dataset {
                    root: p("out/smoke"),
                    scene: Some("scene_2".into()),
                },
            ),
            (
                "tum:rgbd/fr1_desk",
                SourceSpec::Tum {
                    dir: p("rgbd/fr1_desk"),
                },
            ),
            (
                "bop:ycbv/test#48",
                SourceSpec::Bop {
                    dir: p("ycbv/test"),
                    scene: Some("48".into()),
                },
            ),
            (
                "raw:/tmp/d.raw",
                SourceSpec::Raw {
                    file: p("/tmp/d.raw"),
                },
            ),
            (
                "mcap:bags/run_3",
                SourceSpec::Mcap {
                    bag: p("bags/run_3"),
                    topic: None,
                },
            ),
            (
                "mcap:run.mcap#/camera/depth/image_rect_raw",
                SourceSpec::Mcap {
                    bag: p("run.mcap"),
                    topic: Some("/camera/depth/image_rect_raw".into()),
                },
            ),
        ] {
            assert_eq!(text.parse::<SourceSpec>().unwrap(), spec, "{text}");
            assert_eq!(spec.to_string(), text);
        }
    }

    #[test]
    #[cfg(unix)]
    fn a_recording_path_that_is_not_utf8_is_kept_byte_for_byte() {
        use std::ffi::OsStr;
        use std::os::unix::ffi::OsStrExt;
        let dir = OsStr::from_bytes(b"/data/caf\xe9");
        let spec = |b: &[u8]| SourceSpec::from_os_str(OsStr::from_bytes(b));
        assert_eq!(
            spec(b"tum:/data/caf\xe9").unwrap(),
            SourceSpec::Tum { dir: dir.into() }
        );
        assert_eq!(
            spec(b"dataset:/data/caf\xe9#scene_2").unwrap(),
            SourceSpec::Dataset {
                root: dir.into(),
                scene: Some("scene_2".into())
            }
        );
        assert_eq!(
            spec(b"raw:/data/caf\xe9").unwrap(),
            SourceSpec::Raw { file: dir.into() }
        );
        for (b, why) in [
            (
                &b"dataset:/data/caf\xe9#"[..],
                "the scene after `#` is empty",
            ),
            (b"bop:/d#sc\xe9ne", "the scene is not UTF-8"),
            (b"v4l:/dev/vid\xe9o0", "only a recording's path"),
            (b"caf\xe9", "the kind is not UTF-8"),
        ] {
            let e = spec(b).unwrap_err().to_string();
            assert!(e.contains(why), "{e}");
        }
        assert_eq!(
            spec(b"mcap:/data/caf\xe9#camera/depth").unwrap(),
            SourceSpec::Mcap {
                bag: dir.into(),
                topic: Some("/camera/depth".into())
            }
        );
        // Text specs parse as before.
        assert_eq!(
            spec(b"synthetic:3").unwrap(),
            SourceSpec::Synthetic { seed: Some(3) }
        );
    }

    #[test]
    fn bad_specs_say_why_and_list_the_forms() {
        for (text, why) in [
            ("v4l2:/dev/video0", "unknown kind `v4l2`"),
            ("/data/scene", "unknown kind `/data/scene`"),
            ("tum:", "the path is empty"),
            ("raw:", "the path is empty"),
            ("mcap:", "the path is empty"),
            ("mcap:run.mcap#", "the topic after `#` is empty"),
            ("synthetic:", "the seed is not an unsigned integer"),
            ("synthetic:-3", "the seed is not an unsigned integer"),
            ("bop:ycbv/test#", "the scene after `#` is empty"),
            ("dataset:#scene_1", "the path is empty"),
        ] {
            let e = text.parse::<SourceSpec>().unwrap_err().to_string();
            assert!(e.contains(why) && e.contains(ACCEPTED_FORMS), "{text}: {e}");
        }
    }

    #[test]
    fn opens_synthetic_and_dataset_sources() {
        let opts = SourceOptions {
            synthetic_frames: Some(2),
            ..SourceOptions::default()
        };
        let mut s = "synthetic:5"
            .parse::<SourceSpec>()
            .unwrap()
            .open(&opts)
            .unwrap();
        assert_eq!(s.frames_hint(), Some(2));
        assert_eq!(s.nominal_rate_hz(), Some(30.0));
        let (w, h) = s.size();
        let mut frame = DepthFrame::new(w, h);
        assert_eq!(s.fill(&mut frame).unwrap(), SourceStatus::Frame);
        assert!(
            !frame.detections.is_empty(),
            "the synthetic detector sees a target"
        );
        assert_eq!(frame.name.as_str(), "synthetic_5/0000");

        let root = test_data::dataset("spec_dataset", 2);
        let spec = SourceSpec::Dataset {
            root: root.clone(),
            scene: None,
        };
        let s = spec.open(&SourceOptions::default()).unwrap();
        assert_eq!(s.frames_hint(), Some(2), "the only scene");
        let spec = SourceSpec::Dataset {
            root: root.clone(),
            scene: Some("scene_9".into()),
        };
        let e = spec
            .open(&SourceOptions::default())
            .err()
            .unwrap()
            .to_string();
        assert!(e.contains("scene_9"), "{e}");
        std::fs::remove_dir_all(&root).ok();
    }

    #[test]
    fn recordings_find_their_camera_or_say_they_need_one() {
        let root = test_data::dataset("spec_recordings", 2);
        let ds = Dataset::open(&root).unwrap();
        let tum = root.join("tum");
        crate::app::export::tum(&ds, "scene_1", &tum).unwrap();
        let spec = SourceSpec::Tum { dir: tum.clone() };
        let s = spec.open(&SourceOptions::default()).unwrap();
        assert_eq!(
            (s.frames_hint(), s.intrinsics()),
            (Some(2), ds.intrinsics())
        );
        std::fs::remove_file(tum.join("camera.toml")).unwrap();
        let e = spec
            .open(&SourceOptions::default())
            .err()
            .unwrap()
            .to_string();
        assert!(
            e.contains("needs a camera") && e.contains("camera.toml"),
            "{e}"
        );
        // A camera file given beside the spec; a bad one is rejected with its name.
        let nocs = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
            .join("firmware_config/cameras/nocs_real275.toml");
        let opts = SourceOptions {
            camera: Some(nocs),
            ..SourceOptions::default()
        };
        assert_eq!(spec.open(&opts).unwrap().size(), (640, 480));
        let opts = SourceOptions {
            camera: Some(root.join("nope.toml")),
            ..SourceOptions::default()
        };
        let e = spec.open(&opts).err().unwrap().to_string();
        assert!(e.contains("nope.toml"), "{e}");

        let raw = root.join("raw");
        crate::app::export::raw(&ds, "scene_1", &raw).unwrap();
        let spec = SourceSpec::Raw {
            file: raw.join("depth.raw"),
        };
        let opts = SourceOptions {
            rate_hz: Some(15.0),
            ..SourceOptions::default()
        };
        let s = spec.open(&opts).unwrap();
        assert_eq!(
            (s.frames_hint(), s.nominal_rate_hz()),
            (Some(2), Some(15.0))
        );

        crate::app::export::bop(&ds, "scene_1", &root.join("bop")).unwrap();
        let spec: SourceSpec = format!("bop:{}#1", root.join("bop").display())
            .parse()
            .unwrap();
        assert_eq!(
            spec.open(&opts).unwrap().frames_hint(),
            Some(2),
            "1 → 000001"
        );

        let spec = SourceSpec::Tum {
            dir: root.join("missing"),
        };
        let e = spec.open(&opts).err().unwrap().to_string();
        assert!(
            e.contains("does not exist") && e.contains(ACCEPTED_FORMS),
            "{e}"
        );
        std::fs::remove_dir_all(&root).ok();
    }
}
