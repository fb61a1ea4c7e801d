// Temporary diagnostic: AE similarity profile over size and depth at the ground-truth centre.
use icaps::app::track::{TrackOptions, load_kit};
use icaps::codebook::normalise;
use icaps::dataset::Dataset;
use icaps::filter::crop::{DepthView, crop_normalised};
use icaps::geometry::roi::{Roi, uvz_from_translation};
use icaps::geometry::rotation::{allocentric_from_egocentric, symmetric_rotation_error_deg};
fn main() {
    let a: Vec<String> = std::env::args().collect();
    let (scene, inst, frame) = (
        &a[1],
        a[2].parse::<u8>().unwrap(),
        a[3].parse::<u32>().unwrap(),
    );
    let ds = Dataset::open(std::path::Path::new("data/synth275")).unwrap();
    let k = ds.info().intrinsics;
    let data = ds.read_frame(scene, frame).unwrap();
    let o = data
        .annotation
        .objects
        .iter()
        .find(|o| o.instance_id == inst)
        .unwrap();
    let mut kit = load_kit(o.category, &TrackOptions::new()).unwrap();
    let uvz = uvz_from_translation(&k, &o.pose.translation_m).unwrap();
    let view = DepthView {
        width: data.width,
        height: data.height,
        depth_mm: &data.depth_mm,
    };
    let s0 = o.pose.size_m;
    let allo = allocentric_from_egocentric(&o.pose.rotation, &o.pose.translation_m);
    let mut crops = vec![0.0f32; 8 * 4096];
    let mut codes = vec![0.0f32; 8 * 128];
    let mut sim = vec![0.0f32; 8 * kit.codebook.len()];
    for dz in [-0.04f32, -0.02, 0.0, 0.02, 0.04] {
        let mut line = format!("dz {dz:+.2}:");
        let scales = [0.7f32, 0.8, 0.9, 1.0, 1.1, 1.2, 1.3, 1.4];
        for (i, f) in scales.iter().enumerate() {
            let s = s0 * f;
            let z = uvz.z + dz;
            let roi = Roi::of_hypothesis(&k, uvz.x, uvz.y, z, s, kit.codebook.header.side_per_size)
                .unwrap();
            crop_normalised(view, &roi, z, s, 64, &mut crops[i * 4096..(i + 1) * 4096]);
        }
        kit.models.encoder.encode(&crops, &mut codes).unwrap();
        codes.chunks_mut(128).for_each(normalise);
        kit.codebook.similarity(&codes, 8, &mut sim);
        let m = kit.codebook.len();
        for (i, f) in scales.iter().enumerate() {
            let row = &sim[i * m..(i + 1) * m];
            let (best, v) = row
                .iter()
                .enumerate()
                .max_by(|a, b| a.1.total_cmp(b.1))
                .unwrap();
            let err = symmetric_rotation_error_deg(
                &kit.codebook.grid().rotations()[best],
                &allo,
                o.category.is_y_symmetric(),
            );
            line += &format!("  s×{f:.1}: {v:.3} ({err:.0}°)");
        }
        println!("{line}");
    }
}
