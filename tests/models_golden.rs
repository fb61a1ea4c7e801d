//! Golden tests of the shipped models: every category in `models/` loads against its manifest
//! (hashes and shapes), and tract reproduces the outputs the training framework recorded for
//! the golden inputs (`models/<category>/golden_*`), within the manifest's tolerance; the int8
//! encoder, whose integer kernels round differently from onnxruntime's, must keep its codes'
//! direction (cosine ≥ 0.995) instead (`icaps::nn::golden`, which `icaps models check` runs too). A replaced or truncated file is refused with an error
//! that names it.

use icaps::Category;
use icaps::nn::golden::{MIN_COSINE, check_category};
use icaps::nn::manifest::Manifest;
use icaps::nn::{CategoryModels, ModelError, Net, Precision};
use std::path::PathBuf;

fn shipped(category: Category) -> Option<PathBuf> {
    let dir = CategoryModels::dir_of(&CategoryModels::shipped_root(), category);
    dir.join("manifest.toml").is_file().then_some(dir)
}

#[test]
fn every_shipped_model_reproduces_its_golden_outputs_in_tract() {
    let mut checked = 0;
    for category in Category::ALL {
        let Some(dir) = shipped(category) else {
            continue;
        };
        let results = check_category(&dir, category).unwrap();
        let names: Vec<&str> = results.iter().map(|r| r.name.as_str()).collect();
        for want in ["encoder", "latentnet", "sdf_decoder"] {
            assert!(
                names.contains(&want),
                "{category}: no golden {want}: {names:?}"
            );
        }
        for r in &results {
            assert!(r.passed, "{category}: {r:?}");
            if r.tolerance.is_none() {
                assert!(r.min_cosine >= MIN_COSINE, "{category}: {r:?}");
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
fn a_wrong_recorded_output_fails_the_check() {
    let category = Category::Can;
    let src = shipped(category).unwrap();
    let tmp = std::env::temp_dir().join(format!("icaps_golden_{}", std::process::id()));
    std::fs::create_dir_all(&tmp).unwrap();
    for e in std::fs::read_dir(&src).unwrap() {
        let p = e.unwrap().path();
        std::fs::copy(&p, tmp.join(p.file_name().unwrap())).unwrap();
    }
    // Perturb the recorded LatentNet output by 0.01 (a wrong export would differ by more) and
    // record the new file's hash, as a re-export with a bug would.
    let m = Manifest::load(&tmp, category).unwrap();
    let g = &m.golden["latentnet"];
    let out = tmp.join(&g.output_file);
    let mut arr = icaps::npy::read_f32(&out).unwrap();
    arr.data[0] += 0.01;
    icaps::npy::write(&out, &arr.shape, &arr.data).unwrap();
    let text = std::fs::read_to_string(tmp.join("manifest.toml")).unwrap();
    let sha = icaps::nn::manifest::sha256_file(&out).unwrap();
    std::fs::write(
        tmp.join("manifest.toml"),
        text.replacen(&g.output_sha256, &sha, 1),
    )
    .unwrap();
    let results = check_category(&tmp, category).unwrap();
    let latent = results.iter().find(|r| r.name == "latentnet").unwrap();
    assert!(!latent.passed, "{latent:?}");
    assert!((latent.max_abs_diff - 0.01).abs() < 2e-3, "{latent:?}");
    assert!(
        results
            .iter()
            .filter(|r| r.name != "latentnet")
            .all(|r| r.passed)
    );
    std::fs::remove_dir_all(&tmp).ok();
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
