//! `icaps datagen`: write a category's training data (see `icaps::datagen`).

use crate::Error;
use crate::app::progress;
use crate::datagen::ae::{PairMaker, PairRows};
use crate::datagen::clouds::CloudMaker;
use crate::datagen::instances::{self, TrainingShape};
use crate::datagen::{DatagenSpec, sdf};
use crate::mesh::{LodMesh, UpAxis};
use crate::npy;
use crate::rng::Rng;
use crate::world::shapes::{self, Split};
use rayon::prelude::*;
use serde::Serialize;
use std::path::{Path, PathBuf};

/// Options of `icaps datagen` beyond the spec.
#[derive(Debug, Clone)]
pub struct DatagenOptions {
    /// A folder of the user's meshes to train on instead of the procedural instances (80 % of
    /// them train, 20 % validate; at least 2 meshes).
    pub meshes: Option<PathBuf>,
    pub up: UpAxis,
    pub show_progress: bool,
}

#[derive(Serialize)]
struct Meta<'a> {
    format_version: u32,
    #[serde(flatten)]
    spec: &'a DatagenSpec,
    train_instances: Vec<String>,
    val_instances: Vec<String>,
    canonical: String,
    source: String,
}

/// One partial cloud: its instance index and its points, flattened x, y, z.
type Cloud = (i32, Vec<f32>);

/// The auto-encoder arrays of one split, row-major: crops `[n, px, px]`, rotations `[n, 4]`
/// (allocentric `[w, x, y, z]`).
struct AeArrays {
    input: Vec<u8>,
    target: Vec<u8>,
    mask: Vec<u8>,
    rotation: Vec<f32>,
}

/// Pairs per parallel chunk (each chunk owns a renderer and its buffers).
const CHUNK: usize = 256;

fn ae_arrays(
    spec: &DatagenSpec,
    canonical: &crate::mesh::Mesh,
    shapes: &[TrainingShape],
    clutter: &[TrainingShape],
    n: usize,
    stream: u64,
    bar: &indicatif::ProgressBar,
) -> crate::Result<AeArrays> {
    let px2 = spec.crop_px * spec.crop_px;
    // Once per call, shared by every chunk's pair maker.
    let canonical_lod = LodMesh::new(canonical);
    let mut a = AeArrays {
        input: vec![0u8; n * px2],
        target: vec![0u8; n * px2],
        mask: vec![0u8; n * px2],
        rotation: vec![0f32; n * 4],
    };
    a.input
        .par_chunks_mut(CHUNK * px2)
        .zip(a.target.par_chunks_mut(CHUNK * px2))
        .zip(a.mask.par_chunks_mut(CHUNK * px2))
        .zip(a.rotation.par_chunks_mut(CHUNK * 4))
        .enumerate()
        .try_for_each(|(c, (((inp, tgt), msk), rot))| {
            let mut maker = PairMaker::new(spec, &canonical_lod);
            let mut rng = Rng::derive(spec.seed, &[stream, c as u64]);
            for (((i, t), m), r) in inp
                .chunks_mut(px2)
                .zip(tgt.chunks_mut(px2))
                .zip(msk.chunks_mut(px2))
                .zip(rot.chunks_mut(4))
            {
                let shape = &shapes[rng.below(shapes.len())];
                let k = rng.below(4);
                let others: Vec<&TrainingShape> =
                    (0..k).map(|_| &clutter[rng.below(clutter.len())]).collect();
                let rows = PairRows {
                    input: i,
                    target: t,
                    mask: m,
                    rotation: r,
                };
                maker.make(shape, &others, &mut rng, rows)?;
                bar.inc(1);
            }
            Ok::<(), Error>(())
        })?;
    Ok(a)
}

fn write_ae(
    out: &Path,
    prefix: &str,
    spec: &DatagenSpec,
    arrays: AeArrays,
    n: usize,
) -> crate::Result<()> {
    let shape = [n, spec.crop_px, spec.crop_px];
    let path = |name: &str| out.join(format!("{prefix}ae_{name}.npy"));
    npy::write(&path("input"), &shape, &arrays.input)?;
    npy::write(&path("target"), &shape, &arrays.target)?;
    npy::write(&path("mask"), &shape, &arrays.mask)?;
    Ok(npy::write(&path("rotation"), &[n, 4], &arrays.rotation)?)
}

fn write_sdf(
    out: &Path,
    prefix: &str,
    spec: &DatagenSpec,
    shapes: &[TrainingShape],
    stream: u64,
) -> crate::Result<()> {
    let results: Vec<crate::Result<_>> = shapes
        .par_iter()
        .enumerate()
        .map(|(i, s)| {
            let mut rng = Rng::derive(spec.seed, &[stream, i as u64]);
            let (p, v) = sdf::samples(s, spec.sdf_samples, &mut rng)?;
            let surf = sdf::outer_surface(s, spec.surface_samples, &mut rng)?;
            Ok((p, v, surf))
        })
        .collect();
    let (mut pts, mut vals, mut surf) = (Vec::new(), Vec::new(), Vec::new());
    for r in results {
        let (p, v, s) = r?;
        if s.len() < spec.surface_samples {
            return Err(Error::Usage(format!(
                "too few outer-surface samples ({} of {})",
                s.len(),
                spec.surface_samples
            )));
        }
        pts.extend(p.iter().flat_map(|q| [q.x, q.y, q.z]));
        vals.extend(v);
        surf.extend(s.iter().flat_map(|q| [q.x, q.y, q.z]));
    }
    let n = shapes.len();
    npy::write(
        &out.join(format!("{prefix}sdf_points.npy")),
        &[n, spec.sdf_samples, 3],
        &pts,
    )?;
    npy::write(
        &out.join(format!("{prefix}sdf_values.npy")),
        &[n, spec.sdf_samples],
        &vals,
    )?;
    Ok(npy::write(
        &out.join(format!("{prefix}surface_points.npy")),
        &[n, spec.surface_samples, 3],
        &surf,
    )?)
}

fn write_clouds(
    out: &Path,
    prefix: &str,
    spec: &DatagenSpec,
    shapes: &[TrainingShape],
    stream: u64,
) -> crate::Result<()> {
    let per: Vec<crate::Result<Vec<Cloud>>> = shapes
        .par_iter()
        .enumerate()
        .map(|(i, s)| {
            let mut maker = CloudMaker::default();
            let mut rng = Rng::derive(spec.seed, &[stream, i as u64]);
            let mut got = Vec::new();
            let mut tries = 0;
            while got.len() < spec.clouds_per_instance && tries < 4 * spec.clouds_per_instance {
                tries += 1;
                if let Some(c) = maker.make(s, spec.cloud_points, &mut rng)? {
                    got.push((i as i32, c.iter().flat_map(|p| [p.x, p.y, p.z]).collect()));
                }
            }
            Ok(got)
        })
        .collect();
    let mut flat: Vec<Cloud> = Vec::new();
    for p in per {
        flat.extend(p?);
    }
    let ids: Vec<i32> = flat.iter().map(|c| c.0).collect();
    let pts: Vec<f32> = flat.iter().flat_map(|c| c.1.iter().copied()).collect();
    npy::write(
        &out.join(format!("{prefix}pc_points.npy")),
        &[ids.len(), spec.cloud_points, 3],
        &pts,
    )?;
    Ok(npy::write(
        &out.join(format!("{prefix}pc_instance.npy")),
        &[ids.len()],
        &ids,
    )?)
}

/// Write the training data of `spec` into `out`.
///
/// # Errors
/// Files that cannot be written, or unusable user meshes.
pub fn run(spec: &DatagenSpec, opts: &DatagenOptions, out: &Path) -> crate::Result<()> {
    std::fs::create_dir_all(out).map_err(|source| Error::Io {
        path: out.to_path_buf(),
        source,
    })?;
    let (train, val, source) = match &opts.meshes {
        Some(dir) => {
            let mut all = instances::user_meshes(dir, opts.up, None)?;
            if all.len() < 2 {
                return Err(Error::Usage(format!(
                    "{}: need at least 2 meshes (train and validation)",
                    dir.display()
                )));
            }
            let n_val = (all.len() / 5).max(1);
            let val = all.split_off(all.len() - n_val);
            (all, val, format!("meshes in {}", dir.display()))
        }
        None => (
            instances::split(spec.category, Split::Train, spec.train_count),
            instances::split(spec.category, Split::Val, spec.val_count),
            "procedural".to_string(),
        ),
    };
    let canonical = shapes::canonical(spec.category);
    let mut crng = Rng::derive(spec.seed, &[0xC1]);
    let clutter: Vec<TrainingShape> = (0..24)
        .map(|_| TrainingShape::distractor(shapes::distractor(&mut crng)))
        .collect();

    let total = (spec.ae_pairs + spec.val_ae_pairs) as u64;
    let bar = progress::bar(total, "ae pairs");
    if !opts.show_progress {
        bar.set_draw_target(indicatif::ProgressDrawTarget::hidden());
    }
    let a = ae_arrays(
        spec,
        &canonical.mesh,
        &train,
        &clutter,
        spec.ae_pairs,
        1,
        &bar,
    )?;
    write_ae(out, "", spec, a, spec.ae_pairs)?;
    let a = ae_arrays(
        spec,
        &canonical.mesh,
        &val,
        &clutter,
        spec.val_ae_pairs,
        2,
        &bar,
    )?;
    write_ae(out, "val_", spec, a, spec.val_ae_pairs)?;
    bar.finish_and_clear();
    write_sdf(out, "", spec, &train, 3)?;
    write_sdf(out, "val_", spec, &val, 4)?;
    write_clouds(out, "", spec, &train, 5)?;
    write_clouds(out, "val_", spec, &val, 6)?;

    let meta = Meta {
        format_version: 1,
        spec,
        train_instances: train.iter().map(|s| s.name.clone()).collect(),
        val_instances: val.iter().map(|s| s.name.clone()).collect(),
        canonical: canonical.name.clone(),
        source,
    };
    let path = out.join("meta.json");
    let text =
        serde_json::to_string_pretty(&meta).map_err(|e| Error::Usage(format!("meta.json: {e}")))?;
    std::fs::write(&path, text).map_err(|source| Error::Io { path, source })
}
