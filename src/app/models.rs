//! `icaps models check DIR`: load a category's model folder (manifest, hashes, shapes) in
//! tract and compare every golden pair. The training smoke test runs it on what it exported.

use crate::Category;
use crate::nn::Precision;
use crate::nn::golden::{self, GoldenResult};
use crate::tracker::kit::CategoryKit;
use std::fmt::Write as _;
use std::path::Path;

/// Check the models in `dir` (a `models/<category>` folder): every network loads in tract
/// against the manifest, at both precisions where shipped, and reproduces its golden outputs.
/// Returns the report to print.
///
/// # Errors
/// A file is missing, changed or unloadable ([`crate::nn::ModelError`], naming it), or a golden
/// pair disagrees ([`crate::Error::Usage`] with the report).
pub fn check(dir: &Path, category: Category) -> crate::Result<String> {
    // What `track` loads, through its own code: a folder passing here loads there.
    let f32_models = CategoryKit::check_models(dir, category, Precision::F32)?;
    if f32_models.manifest.nets.encoder_int8.is_some() {
        CategoryKit::check_models(dir, category, Precision::Int8)?;
    }
    let results = golden::check_category(dir, category)?;
    let report = format_report(dir, category, &results);
    if results.is_empty() || results.iter().any(|r| !r.passed) {
        return Err(crate::Error::Usage(format!(
            "{report}golden check failed{}",
            if results.is_empty() {
                ": the manifest lists no golden pairs"
            } else {
                ""
            }
        )));
    }
    Ok(report)
}

fn format_report(dir: &Path, category: Category, results: &[GoldenResult]) -> String {
    let mut s = format!(
        "{} ({category}): tract loads every network\n",
        dir.display()
    );
    for r in results {
        let bound = match r.tolerance {
            Some(t) => format!("max |diff| {:.2e} ≤ {t:.1e}", r.max_abs_diff),
            None => format!(
                "min cosine {:.5} ≥ {} (int8)",
                r.min_cosine,
                golden::MIN_COSINE
            ),
        };
        let _ = writeln!(
            s,
            "  {:<14} {:<28} {bound}: {}",
            r.name,
            r.net,
            if r.passed { "ok" } else { "FAILED" }
        );
    }
    s
}

/// Write every category's canonical instance (the shape its codebook renders) as
/// `<root>/<category>/canonical.ply`, for builds without the synthetic world. Returns the files.
///
/// # Errors
/// A folder or file cannot be written.
#[cfg(feature = "world")]
pub fn write_canonical(root: &Path) -> crate::Result<Vec<std::path::PathBuf>> {
    let mut written = Vec::new();
    for category in Category::ALL {
        let dir = crate::nn::CategoryModels::dir_of(root, category);
        std::fs::create_dir_all(&dir).map_err(|source| crate::Error::Io {
            path: dir.clone(),
            source,
        })?;
        let path = dir.join(crate::tracker::kit::CANONICAL_FILE);
        crate::world::shapes::canonical(category)
            .mesh
            .write_ply(&path)?;
        written.push(path);
    }
    Ok(written)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nn::CategoryModels;
    use sha2::{Digest, Sha256};

    #[test]
    fn a_decoder_that_track_would_refuse_fails_the_check() {
        let shipped = CategoryModels::dir_of(&CategoryModels::shipped_root(), Category::Mug);
        let dir = std::env::temp_dir().join(format!("icaps-check-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        for e in std::fs::read_dir(&shipped).unwrap() {
            let p = e.unwrap().path();
            std::fs::copy(&p, dir.join(p.file_name().unwrap())).unwrap();
        }
        // Weights whose hash the manifest agrees with (a re-hashed edit) but that do not load.
        let weights = dir.join("sdf_decoder.weights.json");
        let old = format!("{:x}", Sha256::digest(std::fs::read(&weights).unwrap()));
        let body = br#"{"format": "icaps-sdf-mlp", "version": 1, "layers": []}"#;
        std::fs::write(&weights, body).unwrap();
        let new = format!("{:x}", Sha256::digest(body));
        let manifest = dir.join("manifest.toml");
        let text = std::fs::read_to_string(&manifest).unwrap();
        assert!(text.contains(&old));
        std::fs::write(&manifest, text.replace(&old, &new)).unwrap();
        let err = check(&dir, Category::Mug).unwrap_err().to_string();
        assert!(err.contains("sdf_decoder.weights.json"), "{err}");
        std::fs::remove_dir_all(&dir).ok();
    }
}
