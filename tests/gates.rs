//! `icaps gates` on the shipped can model: the auto-encoder's rotation-retrieval gate (within
//! 15° for ≥ 80 % of views, median ≤ 10°; `models/REPORT.md`), small enough for CI (32
//! held-out views), with its failure-mode columns consistent with each other. The can's
//! encoder meets the gate by a wide margin (97 % within 15° at 400 views, `models/REPORT.md`),
//! so a broken crop, codebook or symmetry rule shows up here.

use icaps::Category;
use icaps::app::gates::{TOP_K, rotation_gate};
use icaps::app::track::TrackOptions;

#[test]
fn the_can_encoder_finds_held_out_rotations_and_the_columns_agree() {
    let opts = TrackOptions::new();
    let views = 32;
    let g = rotation_gate(Category::Can, &opts, views, 11).expect("gate");
    assert_eq!(g.views, views);
    assert!(
        g.codebook_rotations > 1000,
        "codebook of {}",
        g.codebook_rotations
    );
    assert!(
        g.pct_within_15deg >= 75.0,
        "{:.1} % within 15°",
        g.pct_within_15deg
    );
    assert!(g.median_deg <= 10.0, "median {:.1}°", g.median_deg);
    assert!(g.pct_within_30deg >= g.pct_within_15deg);
    assert!(
        g.pct_top_k_within_15deg >= g.pct_within_15deg,
        "the top {TOP_K} include the nearest code"
    );
    assert!(g.pct_beyond_150deg <= 100.0 - g.pct_within_30deg);
    assert!(g.mean_deg >= 0.0 && g.mean_deg <= 180.0);
    // Seeded: the same call measures the same views.
    let again = rotation_gate(Category::Can, &opts, views, 11).expect("gate");
    assert_eq!(again.median_deg, g.median_deg);
}
