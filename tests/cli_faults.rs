//! The release binary on a broken or hostile smoke suite: a crowded frame keeps its best
//! detections instead of being skipped, a run that tracks nothing says so with a non-zero exit,
//! Ctrl-C (SIGINT) stops a run with every line of its prediction file whole, and a recording
//! tracked as a `--source` writes predictions that evaluate against it.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn icaps(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_icaps"))
        .args(args)
        .output()
        .expect("run icaps")
}

fn text(b: &[u8]) -> String {
    String::from_utf8_lossy(b).into_owned()
}

/// A fresh smoke suite (six scenes, one target each) with `frames` frames per scene.
fn smoke(tag: &str, frames: u32) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("icaps-faults-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let data = dir.join("data");
    let out = icaps(&[
        "synth",
        "--suite",
        "smoke",
        "--frames",
        &frames.to_string(),
        "--out",
        data.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    data
}

/// Rewrite every frame's detections of `scene` with `edit`.
fn edit_detections(data: &Path, scene: &str, edit: impl Fn(&mut Vec<serde_json::Value>)) {
    let path = data.join(scene).join("annotations.json");
    let mut frames: Vec<serde_json::Value> =
        serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
    for f in &mut frames {
        edit(f["detections"].as_array_mut().unwrap());
    }
    std::fs::write(&path, serde_json::to_string(&frames).unwrap()).unwrap();
}

/// `icaps track --dataset data --categories can --out pred`.
fn track_cans(data: &Path, pred: &Path) -> Output {
    icaps(&[
        "track",
        "--dataset",
        data.to_str().unwrap(),
        "--categories",
        "can",
        "--out",
        pred.to_str().unwrap(),
    ])
}

/// The prediction file's lines, each parsed (a cut line fails here).
fn prediction_lines(path: &Path) -> Vec<serde_json::Value> {
    std::fs::read_to_string(path)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap_or_else(|e| panic!("cut line {l:?}: {e}")))
        .collect()
}

#[test]
fn a_crowded_frame_keeps_its_best_detections() {
    let data = smoke("crowded", 6);
    // 40 detections a frame: the object's own and 39 weak ones without pixels.
    edit_detections(&data, "scene_4", |dets| {
        let own = dets[0].clone();
        for i in 0..39 {
            let mut d = own.clone();
            d["det_id"] = (i + 2).into();
            d["track_id"] = (i + 100).into();
            d["score"] = 0.05.into();
            dets.push(d);
        }
    });
    let pred = data.with_file_name("crowded.jsonl");
    let out = track_cans(&data, &pred);
    let stdout = text(&out.stdout);
    assert!(out.status.success(), "{stdout}{}", text(&out.stderr));
    assert_eq!(prediction_lines(&pred).len(), 6, "{stdout}");
    // 8 of 40 dropped on each of the 6 frames, and said.
    assert!(
        stdout.contains("0 unreadable frames skipped, 48 detections dropped"),
        "{stdout}"
    );
}

#[test]
fn a_run_that_tracks_nothing_fails_and_says_why() {
    let data = smoke("nothing", 4);
    // The can's detections labelled as another category: the can track never starts.
    edit_detections(&data, "scene_4", |dets| {
        for d in dets {
            d["category"] = "mug".into();
        }
    });
    let pred = data.with_file_name("nothing.jsonl");
    let out = track_cans(&data, &pred);
    let stderr = text(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{stderr}");
    assert!(stderr.contains("nothing tracked: 4 frames"), "{stderr}");
    assert!(prediction_lines(&pred).is_empty());
}

#[cfg(unix)]
#[test]
fn sigint_stops_a_run_with_its_predictions_whole() {
    // Six scenes of 40 frames: several seconds of tracking, the signal comes in the middle.
    let data = smoke("sigint", 40);
    let pred = data.with_file_name("sigint.jsonl");
    let child = Command::new(env!("CARGO_BIN_EXE_icaps"))
        .args(["track", "--dataset", data.to_str().unwrap(), "--out"])
        .arg(&pred)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    std::thread::sleep(std::time::Duration::from_millis(2500));
    let kill = Command::new("kill")
        .args(["-INT", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(kill.success());
    let out = child.wait_with_output().unwrap();
    let stderr = text(&out.stderr);
    assert_eq!(out.status.code(), Some(130), "{stderr}");
    assert!(stderr.contains("interrupted"), "{stderr}");
    let lines = prediction_lines(&pred);
    assert!(
        lines.len() < 240,
        "{} predictions: not stopped",
        lines.len()
    );
    // What was written scores: `icaps eval` reads the file whole. (On a slow machine the
    // signal may come while the models load: then the file is empty, and still whole.)
    if lines.is_empty() {
        return;
    }
    let eval = icaps(&[
        "eval",
        "--dataset",
        data.to_str().unwrap(),
        "--pred",
        pred.to_str().unwrap(),
    ]);
    assert!(eval.status.success(), "{}", text(&eval.stderr));
}

#[test]
fn a_recording_tracked_as_a_source_evaluates_as_it_is() {
    let data = smoke("as-source", 6);
    let dir = data.parent().unwrap().join("as-source");
    let pred = dir.join("predictions.jsonl");
    let source = format!("dataset:{}#scene_4", data.display());
    let out = icaps(&[
        "track",
        "--source",
        &source,
        "--categories",
        "can",
        "--out",
        pred.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    // Named as the recording names its sequence and object, the way `--dataset` names them.
    let reference = data.with_file_name("as-dataset.jsonl");
    assert!(track_cans(&data, &reference).status.success());
    let keys = |path: &Path| -> Vec<(String, u64, u64)> {
        prediction_lines(path)
            .iter()
            .map(|l| {
                (
                    l["sequence"].as_str().unwrap().to_string(),
                    l["frame"].as_u64().unwrap(),
                    l["track_id"].as_u64().unwrap(),
                )
            })
            .collect()
    };
    assert_eq!(keys(&pred), keys(&reference));
    let json = dir.join("eval.json");
    let eval = icaps(&[
        "eval",
        "--dataset",
        data.to_str().unwrap(),
        "--pred",
        pred.to_str().unwrap(),
        "--json",
        json.to_str().unwrap(),
    ]);
    assert!(eval.status.success(), "{}", text(&eval.stderr));
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!(report["unmatched_predictions"], 0, "{report}");
    let can = report["sequences"]
        .as_array()
        .unwrap()
        .iter()
        .find(|s| s["scene"] == "scene_4")
        .expect("scene_4 scored");
    assert_eq!(can["summary"]["missing_frames"], 0, "{can}");
}
