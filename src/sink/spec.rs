//! Choosing sinks from the command line: `--sink SPEC`, where SPEC is
//!
//! | SPEC                | sink                                                              |
//! |---------------------|-------------------------------------------------------------------|
//! | `jsonl:FILE`        | our prediction JSON lines ([`super::JsonlSink`], created/truncated) |
//! | `tum:DIR`           | one TUM trajectory per track ([`super::TumSink`])                   |
//! | `udp:HOST:PORT`     | one JSON datagram per frame ([`super::UdpSink`]); `[::1]:PORT` for IPv6 |
//! | `zenoh`             | ROS 2 topics over Zenoh (detections, TF, a pose per track: [`super::ros2`]), via the router at `tcp/localhost:7447` (feature `zenoh`) |
//! | `zenoh:ENDPOINT`    | the same, connecting to ENDPOINT (a Zenoh locator, e.g. `tcp/192.168.1.5:7447`) |
//! | `mcap:FILE`         | the same messages recorded as a ROS 2 bag ([`super::BagSink`])      |
//!
//! Several specs feed a [`FanOut`] in the order given.

use super::ros2::Ros2Names;
use super::{BagSink, FanOut, JsonlSink, PoseSink, SinkError, TumSink, UdpSink};
use std::fmt;
use std::path::PathBuf;
use std::str::FromStr;

/// The Zenoh router `rmw_zenoh` sessions connect to by default.
pub const DEFAULT_ZENOH_ENDPOINT: &str = "tcp/localhost:7447";

/// One parsed `--sink` value.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum SinkSpec {
    /// `jsonl:FILE`.
    Jsonl(PathBuf),
    /// `tum:DIR`.
    Tum(PathBuf),
    /// `udp:HOST:PORT` (the `HOST:PORT` part, resolved when opened).
    Udp(String),
    /// `zenoh` or `zenoh:ENDPOINT` (the endpoint to connect to).
    Zenoh(String),
    /// `mcap:FILE`.
    Mcap(PathBuf),
}

/// What the sinks need besides their spec.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SinkContext {
    /// The sequence (scene) name: the JSON-lines `sequence` and the TUM file stem.
    pub sequence: String,
    /// ROS 2 naming for the Zenoh and bag sinks (domain, distribution, namespace, node, frame
    /// id).
    pub ros2: Ros2Names,
}

impl FromStr for SinkSpec {
    type Err = SinkError;

    /// Parse a SPEC of the table above.
    ///
    /// # Errors
    /// [`SinkError::Spec`] naming the spec and what is expected.
    fn from_str(spec: &str) -> Result<Self, SinkError> {
        let bad = |why: &str| SinkError::Spec {
            spec: spec.to_string(),
            why: why.to_string(),
        };
        let (kind, rest) = match spec.split_once(':') {
            Some((k, r)) => (k, Some(r)),
            None => (spec, None),
        };
        let non_empty = |what: &str| match rest {
            Some(r) if !r.is_empty() => Ok(r),
            _ => Err(bad(&format!("expected {kind}:{what}"))),
        };
        match kind {
            "jsonl" => Ok(SinkSpec::Jsonl(non_empty("FILE")?.into())),
            "tum" => Ok(SinkSpec::Tum(non_empty("DIR")?.into())),
            "mcap" => Ok(SinkSpec::Mcap(non_empty("FILE")?.into())),
            "udp" => {
                let target = non_empty("HOST:PORT")?;
                let port_ok = target
                    .rsplit_once(':')
                    .is_some_and(|(host, port)| !host.is_empty() && port.parse::<u16>().is_ok());
                if !port_ok {
                    return Err(bad("expected udp:HOST:PORT with a port in 0..=65535"));
                }
                Ok(SinkSpec::Udp(target.to_string()))
            }
            "zenoh" => match rest {
                None => Ok(SinkSpec::Zenoh(DEFAULT_ZENOH_ENDPOINT.to_string())),
                Some(e) if e.contains('/') && !e.starts_with('/') && !e.ends_with('/') => {
                    Ok(SinkSpec::Zenoh(e.to_string()))
                }
                Some(_) => Err(bad(
                    "expected zenoh or zenoh:ENDPOINT with a Zenoh locator, e.g. \
                     zenoh:tcp/192.168.1.5:7447",
                )),
            },
            _ => Err(bad(
                "unknown sink: expected jsonl:FILE, tum:DIR, udp:HOST:PORT, zenoh[:ENDPOINT] or \
                 mcap:FILE",
            )),
        }
    }
}

impl fmt::Display for SinkSpec {
    /// The spec as it would be typed (parses back to the same value).
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            SinkSpec::Jsonl(p) => write!(f, "jsonl:{}", p.display()),
            SinkSpec::Tum(p) => write!(f, "tum:{}", p.display()),
            SinkSpec::Udp(t) => write!(f, "udp:{t}"),
            SinkSpec::Zenoh(e) => write!(f, "zenoh:{e}"),
            SinkSpec::Mcap(p) => write!(f, "mcap:{}", p.display()),
        }
    }
}

impl SinkSpec {
    /// Open the sink.
    ///
    /// # Errors
    /// The sink's opening error; [`SinkError::Spec`] for `zenoh` in a build without the
    /// `zenoh` feature, and for ROS 2 names that break the naming rules.
    pub fn open(&self, ctx: &SinkContext) -> Result<Box<dyn PoseSink>, SinkError> {
        let sink: Box<dyn PoseSink> = match self {
            SinkSpec::Jsonl(path) => Box::new(JsonlSink::create(path, &ctx.sequence)?),
            SinkSpec::Tum(dir) => Box::new(TumSink::new(dir, &ctx.sequence)?),
            SinkSpec::Udp(target) => Box::new(UdpSink::connect(target)?),
            SinkSpec::Zenoh(endpoint) => self.open_zenoh(endpoint, ctx)?,
            SinkSpec::Mcap(path) => Box::new(BagSink::create(path, &ctx.ros2)?),
        };
        Ok(sink)
    }

    #[cfg(feature = "zenoh")]
    fn open_zenoh(
        &self,
        endpoint: &str,
        ctx: &SinkContext,
    ) -> Result<Box<dyn PoseSink>, SinkError> {
        let options = super::zenoh::ZenohOptions {
            connect: vec![endpoint.to_string()],
            names: ctx.ros2.clone(),
            ..super::zenoh::ZenohOptions::default()
        };
        Ok(Box::new(super::zenoh::ZenohSink::open(options)?))
    }

    #[cfg(not(feature = "zenoh"))]
    fn open_zenoh(&self, _: &str, ctx: &SinkContext) -> Result<Box<dyn PoseSink>, SinkError> {
        // Validate the names anyway, so the message is about the build, not a typo later.
        ctx.ros2.validate().map_err(|e| SinkError::Spec {
            spec: self.to_string(),
            why: e.to_string(),
        })?;
        Err(SinkError::Spec {
            spec: self.to_string(),
            why: "this build has no Zenoh: rebuild with `--features zenoh`, or send \
                  udp:HOST:PORT to scripts/udp_to_ros2.py on the ROS machine"
                .to_string(),
        })
    }

    /// Open every spec, in order, behind one [`FanOut`].
    ///
    /// # Errors
    /// The first spec that fails to open (the ones opened before are dropped).
    pub fn open_all(specs: &[SinkSpec], ctx: &SinkContext) -> Result<FanOut, SinkError> {
        let sinks = specs
            .iter()
            .map(|s| s.open(ctx))
            .collect::<Result<Vec<_>, _>>()?;
        Ok(FanOut::new(sinks))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::report::tests::report;

    #[test]
    fn parses_every_kind_and_displays_back() {
        let cases = [
            (
                "jsonl:out/pred.jsonl",
                SinkSpec::Jsonl("out/pred.jsonl".into()),
            ),
            ("tum:traj", SinkSpec::Tum("traj".into())),
            ("udp:127.0.0.1:9870", SinkSpec::Udp("127.0.0.1:9870".into())),
            ("udp:[::1]:9870", SinkSpec::Udp("[::1]:9870".into())),
            (
                "udp:robot.local:9870",
                SinkSpec::Udp("robot.local:9870".into()),
            ),
            ("zenoh", SinkSpec::Zenoh(DEFAULT_ZENOH_ENDPOINT.into())),
            (
                "zenoh:tcp/10.0.0.2:7447",
                SinkSpec::Zenoh("tcp/10.0.0.2:7447".into()),
            ),
            (
                "mcap:out/poses.mcap",
                SinkSpec::Mcap("out/poses.mcap".into()),
            ),
        ];
        for (text, want) in cases {
            let got: SinkSpec = text.parse().unwrap();
            assert_eq!(got, want, "{text}");
            assert_eq!(got.to_string().parse::<SinkSpec>().unwrap(), want);
        }
    }

    #[test]
    fn rejections_say_what_is_expected() {
        let cases = [
            ("jsonl", "expected jsonl:FILE"),
            ("jsonl:", "expected jsonl:FILE"),
            ("tum:", "expected tum:DIR"),
            ("udp:localhost", "udp:HOST:PORT with a port"),
            ("udp::9870", "udp:HOST:PORT with a port"),
            ("udp:host:70000", "udp:HOST:PORT with a port"),
            ("zenoh:", "zenoh:ENDPOINT with a Zenoh locator"),
            ("zenoh:7447", "zenoh:ENDPOINT with a Zenoh locator"),
            ("ros:x", "unknown sink"),
            ("", "unknown sink"),
        ];
        for (text, why) in cases {
            let err = text.parse::<SinkSpec>().unwrap_err().to_string();
            assert!(
                err.starts_with(&format!("sink {text:?}: ")) && err.contains(why),
                "{text}: {err}"
            );
        }
    }

    #[test]
    fn open_all_fans_out_to_file_and_udp() {
        let dir = std::env::temp_dir().join(format!("icaps-spec-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let rx = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
        rx.set_read_timeout(Some(std::time::Duration::from_secs(5)))
            .unwrap();
        let path = dir.join("p.jsonl");
        let specs: Vec<SinkSpec> = [
            format!("jsonl:{}", path.display()),
            format!("udp:{}", rx.local_addr().unwrap()),
        ]
        .iter()
        .map(|s| s.parse().unwrap())
        .collect();
        let ctx = SinkContext {
            sequence: "scene_1".to_string(),
            ros2: Ros2Names::default(),
        };
        let mut fan = SinkSpec::open_all(&specs, &ctx).unwrap();
        assert_eq!(fan.len(), 2);
        fan.publish(&report(3, &[1, 2])).unwrap();
        fan.finish().unwrap();
        let preds = crate::dataset::prediction::read_predictions(&path).unwrap();
        assert_eq!(preds.len(), 2);
        assert_eq!(preds[0].key(), ("scene_1", 3, 1));
        let mut buf = [0u8; 4096];
        let n = rx.recv(&mut buf).unwrap();
        let d: crate::sink::udp::PoseDatagram = serde_json::from_slice(&buf[..n]).unwrap();
        assert_eq!(d.frame_index, 3);
        assert_eq!(d.objects.len(), 2);
        std::fs::remove_dir_all(&dir).ok();
        // A spec that fails to open names itself.
        let bad = SinkSpec::Jsonl(dir.join("missing").join("x.jsonl"));
        let err = SinkSpec::open_all(&[bad], &ctx).err().unwrap();
        assert!(err.to_string().contains("missing"), "{err}");
    }

    #[cfg(not(feature = "zenoh"))]
    #[test]
    fn zenoh_without_the_feature_says_how_to_get_it() {
        let ctx = SinkContext {
            sequence: "s".to_string(),
            ros2: Ros2Names::default(),
        };
        let err = SinkSpec::Zenoh(DEFAULT_ZENOH_ENDPOINT.to_string())
            .open(&ctx)
            .err()
            .unwrap()
            .to_string();
        assert!(
            err.contains("--features zenoh") && err.contains("udp_to_ros2.py"),
            "{err}"
        );
    }
}
