//! Loss and recovery with the real tracker and the shipped models, on the `recovery` suite
//! (`icaps synth --suite recovery`): two cans per scene, and at frame 25 a hand
//! 1. moves the first can 25 cm across the camera's view in one frame,
//! 2. takes it out of view for 15 frames and puts it back 20 cm away,
//! 3. swaps the two cans over 30 frames, passing side by side.
//!
//! Each moved track must be back on its object (its centre inside the object's bounding sphere
//! from then on, on at least 90 % of the frames) within 10 frames of the event, the first two by a
//! re-initialisation the prediction file reports; in the swap neither track may follow the
//! other can. The frames to recover are printed.

use icaps::app::{synth, track};
use icaps::dataset::Dataset;
use icaps::dataset::prediction::{Prediction, read_predictions};
use icaps::world::suite::RECOVERY_EVENT_FRAME;
use nalgebra::Vector3;
use std::collections::HashMap;
use std::path::PathBuf;

/// A track is on its object while its centre lies inside the object's bounding sphere: an
/// error under half the box diagonal (8–10 cm for these cans; a track that missed a 25 cm move
/// is 25 cm off).
const ON_OBJECT_SIZES: f32 = 0.5;

fn temp_dir(tag: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("icaps-test-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

/// One visible frame of a track: the frame, the prediction, the true centre of its own can,
/// that can's size (box diagonal, metres), and the other can's centre (when visible).
type Seen = (
    u32,
    Option<Prediction>,
    Vector3<f32>,
    f32,
    Option<Vector3<f32>>,
);

/// One track through a scene, frame by frame.
struct Track {
    frames: Vec<Seen>,
}

impl Track {
    fn error(p: &Prediction, truth: &Vector3<f32>) -> f32 {
        (p.translation() - truth).norm()
    }

    /// The first frame at or after `event` from which the track is on its object on at least
    /// 90 % of the remaining frames, as frames after `event`.
    fn frames_to_recover(&self, event: u32) -> Option<u32> {
        let after: Vec<_> = self.frames.iter().filter(|f| f.0 >= event).collect();
        (0..after.len()).find_map(|i| {
            let rest = &after[i..];
            let on = |f: &&Seen| {
                f.1.as_ref()
                    .is_some_and(|p| Track::error(p, &f.2) < ON_OBJECT_SIZES * f.3)
            };
            let good = rest.iter().filter(|f| on(f)).count();
            (on(&rest[0]) && good * 10 >= rest.len() * 9).then(|| rest[0].0 - event)
        })
    }

    /// Starts reported on the last frame.
    fn starts(&self) -> u32 {
        self.frames
            .iter()
            .rev()
            .find_map(|f| f.1.as_ref().and_then(|p| p.starts))
            .unwrap_or(0)
    }

    /// The first frame at or after `event` whose prediction reports more starts than before it.
    fn reinitialised_at(&self, event: u32) -> Option<u32> {
        let before = self
            .frames
            .iter()
            .filter(|f| f.0 < event)
            .filter_map(|f| f.1.as_ref().and_then(|p| p.starts))
            .max()?;
        self.frames
            .iter()
            .filter(|f| f.0 >= event)
            .find(|f| f.1.as_ref().and_then(|p| p.starts) > Some(before))
            .map(|f| f.0)
    }
}

#[test]
fn moved_hidden_and_crossing_objects_are_recovered_within_ten_frames() {
    let dir = temp_dir("recovery");
    let data = dir.join("data");
    synth::run(
        &synth::SynthOptions {
            suite: "recovery".into(),
            seed: None,
            frames: None,
            show_progress: false,
            meshes: None,
        },
        &data,
    )
    .expect("synth recovery");
    let mut opts = track::TrackOptions::new();
    opts.cache = dir.join("cache");
    opts.show_progress = false;
    let pred = dir.join("pred.jsonl");
    let summary = track::run(&data, &pred, &opts).expect("track");
    assert_eq!(summary.sequences, 6);
    let predictions: HashMap<(String, u32, u32), Prediction> = read_predictions(&pred)
        .expect("predictions")
        .into_iter()
        .map(|p| ((p.sequence.clone(), p.frame, p.track_id), p))
        .collect();
    let ds = Dataset::open(&data).expect("dataset");
    let track_of = |scene: &str, own: u8, other: u8| -> Track {
        let mut frames = Vec::new();
        for f in ds.annotations(scene).expect("annotations") {
            let Some(o) = f.objects.iter().find(|o| o.instance_id == own) else {
                continue;
            };
            if o.visible_px == 0 {
                continue;
            }
            let p = predictions.get(&(scene.to_string(), f.frame, u32::from(own)));
            let other = f
                .objects
                .iter()
                .find(|o| o.instance_id == other && o.visible_px > 0)
                .map(|o| o.pose.translation_m);
            frames.push((
                f.frame,
                p.cloned(),
                o.pose.translation_m,
                o.pose.size_m,
                other,
            ));
        }
        Track { frames }
    };

    let at = RECOVERY_EVENT_FRAME;
    let mut failures = Vec::new();
    // 1 and 2: the moved can, from the jump and from its return.
    for (scene, event, what) in [
        ("scene_1", at, "moved 25 cm in one frame"),
        ("scene_2", at + 15, "back in view 20 cm away"),
    ] {
        let t = track_of(scene, 1, 2);
        let recover = t.frames_to_recover(event);
        let reinit = t.reinitialised_at(event);
        eprintln!(
            "{scene} ({what}): re-initialised {} frames after the event, back on the object \
             after {} frames; {} starts in all",
            reinit.map_or("never".into(), |f| (f - event).to_string()),
            recover.map_or("never".into(), |f| f.to_string()),
            t.starts()
        );
        if reinit.is_none_or(|f| f - event > 10) {
            failures.push(format!("{scene}: no re-initialisation within 10 frames"));
        }
        if recover.is_none_or(|f| f > 10) {
            failures.push(format!("{scene}: not back on the object within 10 frames"));
        }
        // The other can was never touched: its track must not be disturbed.
        let still = track_of(scene, 2, 1);
        if still.frames_to_recover(0) != Some(0) {
            failures.push(format!("{scene}: the untouched can's track left it"));
        }
    }
    // 3: the swap. Both tracks stay on their own can, never on the other.
    for (own, other) in [(1u8, 2u8), (2, 1)] {
        let t = track_of("scene_3", own, other);
        let recover = t.frames_to_recover(at);
        let swapped = t
            .frames
            .iter()
            .filter(|f| f.0 >= at)
            .filter(|f| {
                let (Some(p), Some(o)) = (&f.1, f.4) else {
                    return false;
                };
                (p.translation() - o).norm() < Track::error(p, &f.2)
            })
            .count();
        eprintln!(
            "scene_3 (swap), can {own}: on its object from {} frames after the swap began; \
             nearer the other can on {swapped} frames; {} starts",
            recover.map_or("never".into(), |f| f.to_string()),
            t.starts()
        );
        if recover.is_none_or(|f| f > 10) {
            failures.push(format!(
                "scene_3: can {own} not on its object through the swap"
            ));
        }
        // While passing side by side the two can be close; the track may not follow the other.
        if swapped > 3 {
            failures.push(format!("scene_3: can {own}'s track followed the other can"));
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
    assert!(failures.is_empty(), "{failures:#?}");
}

/// A track whose keyframe refinements the sanity limits keep turning down (here: limits no
/// refinement can meet) is declared lost after `lost.rejected_keyframes` of them in a row and
/// starts again from its detection; with the rule off (0) it never does.
#[test]
fn a_track_whose_refinements_keep_being_turned_down_starts_again() {
    let dir = temp_dir("rejected");
    let data = dir.join("data");
    synth::run(
        &synth::SynthOptions {
            suite: "smoke".into(),
            seed: None,
            frames: Some(12),
            show_progress: false,
            meshes: None,
        },
        &data,
    )
    .expect("synth smoke");
    let shipped = std::fs::read_to_string(
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("firmware_config/tracker.toml"),
    )
    .expect("tracker.toml");
    let starts_with = |rejected: u32| -> Vec<(u32, u32, Option<String>)> {
        let config = shipped
            .replacen("max_shift_sizes = 0.3", "max_shift_sizes = 0.00001", 1)
            .replacen("max_turn_deg = 30.0", "max_turn_deg = 0.00001", 1)
            .replacen(
                "rejected_keyframes = 3",
                &format!("rejected_keyframes = {rejected}"),
                1,
            );
        assert_ne!(config, shipped);
        let path = dir.join(format!("tracker_{rejected}.toml"));
        std::fs::write(&path, config).unwrap();
        let mut opts = track::TrackOptions::new();
        opts.cache = dir.join("cache");
        opts.show_progress = false;
        opts.config = Some(path);
        opts.refine_every = Some(1);
        opts.categories = Some(vec![icaps::Category::Can]);
        let pred = dir.join(format!("pred_{rejected}.jsonl"));
        track::run(&data, &pred, &opts).expect("track");
        read_predictions(&pred)
            .expect("predictions")
            .into_iter()
            .map(|p| {
                (
                    p.frame,
                    p.starts.unwrap_or(0),
                    p.state.map(|s| format!("{s:?}")),
                )
            })
            .collect()
    };
    let kept = starts_with(0);
    assert!(kept.iter().all(|p| p.1 == 1), "{kept:?}");
    let restarted = starts_with(2);
    eprintln!("rejected_keyframes = 2: {restarted:?}");
    // Frame 0's first keyframe is turned down, frame 1's too: lost, restarted on frame 2.
    let first_restart = restarted.iter().find(|p| p.1 >= 2).map(|p| p.0);
    assert!(
        first_restart.is_some_and(|f| f <= 3),
        "restarted at {first_restart:?}: {restarted:?}"
    );
    std::fs::remove_dir_all(&dir).ok();
}
