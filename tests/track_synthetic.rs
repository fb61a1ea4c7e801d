//! The real tracker on generated sequences: the `smoke` suite (one 30-frame sequence per
//! category, distractors and sensor noise), tracked with the shipped models from each target's
//! first detection only, scored by the NOCS yardstick. The bounds are ones a broken filter,
//! a wrong frame convention or a mismatched codebook would fail (each is well above what the
//! ground truth perturbed by 3 cm or 15° would score on its own axis).

use icaps::Category;
use icaps::app::{eval, synth, track};
use std::path::PathBuf;

fn temp_dir(tag: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("icaps-test-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

#[test]
fn every_category_is_tracked_from_its_first_detection() {
    let dir = temp_dir("track");
    let data = dir.join("data");
    synth::run(
        &synth::SynthOptions {
            suite: "smoke".into(),
            seed: None,
            frames: Some(30),
            show_progress: false,
        },
        &data,
    )
    .expect("synth smoke");
    let mut opts = track::TrackOptions::new();
    opts.cache = dir.join("cache");
    opts.show_progress = false;
    let pred = dir.join("pred.jsonl");
    let summary = track::run(&data, &pred, &opts).expect("track");
    assert_eq!(summary.sequences, 6);
    assert_eq!(
        summary.predictions, summary.frames,
        "a pose for every frame"
    );
    let report = eval::evaluate_files(&data, &pred).expect("eval");
    for c in &report.categories {
        let s = &c.summary;
        let name = c.category.name();
        let t_cm = s.trans_err_m_all.expect("translation error") * 100.0;
        let r_deg = s.rot_err_deg_all.expect("rotation error");
        eprintln!(
            "{name}: 5°5cm {:.1} %, 10°5cm {:.1} %, IoU25 {:.1} %, R {r_deg:.1}°, T {t_cm:.2} cm",
            s.pct_5deg_5cm, s.pct_10deg_5cm, s.pct_iou25_legacy
        );
        assert!(
            s.pct_iou25_legacy >= 90.0,
            "{name}: IoU25 {}",
            s.pct_iou25_legacy
        );
        assert!(t_cm < 3.0, "{name}: mean translation error {t_cm:.2} cm");
        let r_bound = if c.category == Category::Laptop {
            30.0
        } else {
            20.0
        };
        assert!(r_deg < r_bound, "{name}: mean rotation error {r_deg:.1}°");
    }
    let o = &report.overall;
    assert!(
        o.pct_10deg_5cm >= 40.0,
        "overall 10°5cm {}",
        o.pct_10deg_5cm
    );
    std::fs::remove_dir_all(&dir).ok();
}
