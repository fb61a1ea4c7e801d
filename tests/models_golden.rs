//! Golden tests of the shipped models: every category in `models/` loads against its manifest
//! (hashes and shapes), and tract reproduces the outputs the training framework recorded for
//! the golden inputs (`models/<category>/golden_*`), within the manifest's tolerance; the int8
//! encoder, whose integer kernels round differently from onnxruntime's, must keep its codes'
//! direction (cosine ≥ 0.995) instead. A replaced or truncated file is refused with an error
//! that names it.

use icaps::Category;
use icaps::nn::manifest::{Manifest, verified_path};
use icaps::nn::{CategoryModels, ModelError, Net, Precision};
use icaps::npy::read_f32;
use std::path::{Path, PathBuf};

fn shipped(category: Category) -> Option<PathBuf> {
    let dir = CategoryModels::dir_of(&CategoryModels::shipped_root(), category);
    dir.join("manifest.toml").is_file().then_some(dir)
}

fn run_golden(
    dir: &Path,
    manifest: &Manifest,
    golden: &str,
    net: &icaps::nn::manifest::NetSpec,
) -> (Vec<f32>, Vec<f32>) {
    let g = &manifest.golden[golden];
    let input = read_f32(&verified_path(dir, &g.input_file, &g.input_sha256).unwrap()).unwrap();
    let want = read_f32(&verified_path(dir, &g.output_file, &g.output_sha256).unwrap()).unwrap();
    let path = verified_path(dir, &net.file, &net.sha256).unwrap();
    let mut model = Net::load(&path, net).unwrap();
    let per_in: usize = net.input_shape.iter().product();
    let per_out: usize = net.output_shape.iter().product();
    assert_eq!(
        input.data.len() % per_in,
        0,
        "{golden}: input is whole batches"
    );
    let mut got = vec![0.0f32; input.data.len() / per_in * per_out];
    for (i, o) in input.data.chunks(per_in).zip(got.chunks_mut(per_out)) {
        model.run(i, o).unwrap();
    }
    assert_eq!(got.len(), want.data.len(), "{golden}: output length");
    (got, want.data)
}

fn max_abs_diff(a: &[f32], b: &[f32]) -> f32 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f32::max)
}

#[test]
fn every_shipped_model_reproduces_its_golden_outputs_in_tract() {
    let mut checked = 0;
    for category in Category::ALL {
        let Some(dir) = shipped(category) else {
            continue;
        };
        let m = Manifest::load(&dir, category).unwrap();
        for (golden, net) in [
            ("encoder", &m.nets.encoder),
            ("latentnet", &m.nets.latentnet),
            ("sdf_decoder", &m.nets.sdf_decoder),
        ] {
            let (got, want) = run_golden(&dir, &m, golden, net);
            let tol = m.golden[golden].tolerance.unwrap_or(1e-4);
            let diff = max_abs_diff(&got, &want);
            assert!(
                diff <= tol,
                "{category}/{golden}: max |tract − torch| = {diff} > {tol}"
            );
        }
        if let Some(int8) = &m.nets.encoder_int8 {
            let (got, want) = run_golden(&dir, &m, "encoder_int8", int8);
            let d = m.code_dim;
            for (a, b) in got.chunks(d).zip(want.chunks(d)) {
                let dot: f32 = a.iter().zip(b).map(|(x, y)| x * y).sum();
                let na = a.iter().map(|x| x * x).sum::<f32>().sqrt();
                let nb = b.iter().map(|x| x * x).sum::<f32>().sqrt();
                let cos = dot / (na * nb).max(1e-12);
                assert!(cos >= 0.995, "{category}/encoder_int8: cosine {cos}");
            }
        }
        // The whole category loads through the public entry point as well.
        CategoryModels::load(&dir, category, Precision::F32).unwrap();
        checked += 1;
    }
    // All six categories are shipped; a missing one is a packaging error.
    assert_eq!(checked, Category::ALL.len(), "models/ lacks categories");
}

#[test]
fn a_changed_model_file_is_refused_with_its_name() {
    let category = Category::ALL
        .into_iter()
        .find(|c| shipped(*c).is_some())
        .expect("at least one shipped model");
    let src = shipped(category).unwrap();
    let tmp = std::env::temp_dir().join(format!("icaps_models_{}", std::process::id()));
    std::fs::create_dir_all(&tmp).unwrap();
    for e in std::fs::read_dir(&src).unwrap() {
        let p = e.unwrap().path();
        std::fs::copy(&p, tmp.join(p.file_name().unwrap())).unwrap();
    }
    let m = Manifest::load(&tmp, category).unwrap();
    // Truncate the encoder: the hash check catches it before tract sees it.
    let enc = tmp.join(&m.nets.encoder.file);
    let bytes = std::fs::read(&enc).unwrap();
    std::fs::write(&enc, &bytes[..bytes.len() / 2]).unwrap();
    let err = CategoryModels::load(&tmp, category, Precision::F32).unwrap_err();
    assert!(matches!(err, ModelError::Hash { .. }), "{err}");
    assert!(err.to_string().contains(&m.nets.encoder.file), "{err}");
    // A manifest for another category is refused too.
    let other = Category::ALL.into_iter().find(|c| *c != category).unwrap();
    let err = CategoryModels::load(&tmp, other, Precision::F32).unwrap_err();
    assert!(err.to_string().contains("not"), "{err}");
    // A manifest whose shapes disagree with the graph is refused by tract's shape check.
    std::fs::write(&enc, &bytes).unwrap();
    let mut spec = m.nets.encoder.clone();
    spec.output_shape = vec![spec.output_shape[0], spec.output_shape[1] + 1];
    let err = Net::load(&enc, &spec).unwrap_err();
    assert!(matches!(err, ModelError::Shape { .. }), "{err}");
    std::fs::remove_dir_all(&tmp).ok();
}
