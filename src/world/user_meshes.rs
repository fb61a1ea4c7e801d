//! A user's meshes as the targets of a suite (`icaps synth --meshes DIR`): anyone can measure the
//! tracker on their own objects.
//!
//! # Layout
//! `DIR/<category>/<name>.{obj,stl,ply}`: one folder per category, named as the category is
//! (`bottle`, `bowl`, `camera`, `can`, `laptop`, `mug`), each mesh one instance. A mesh is in
//! metres (or in the unit given by `unit_m`) and in the category's canonical orientation once its
//! up axis (`up`, +y unless the files say otherwise) is turned to y: the front as the generated
//! instances have it (a mug's handle on +x, a camera looking along +z
//! with its grip on −x, a laptop's hinge along x at −z with the user at +z; see
//! [`crate::world::shapes`]). Where it sits does not matter: it is centred on its tight box.
//! Other files are ignored; a mesh outside a category folder, an unknown folder name or a folder
//! without meshes is an error, so a typo does not silently drop objects.

use crate::category::Category;
use crate::mesh::{Mesh, MeshError, UpAxis};
use crate::world::shapes::{Shape, ShapeError};
use std::path::{Path, PathBuf};

/// Why a user's mesh folder could not be read.
#[derive(Debug, thiserror::Error)]
pub enum UserMeshError {
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error(
        "{path}: `{name}` is not a category folder (expected one of: bottle, bowl, camera, can, laptop, mug)"
    )]
    UnknownCategory { path: PathBuf, name: String },
    #[error("{0}: a mesh must be in a folder named by its category, e.g. DIR/mug/my_mug.obj")]
    Loose(PathBuf),
    #[error("{0}: no meshes (.obj, .stl, .ply) in it")]
    Empty(PathBuf),
    #[error("{path}: the unit {unit_m} m must be finite and > 0")]
    Unit { path: PathBuf, unit_m: f32 },
    #[error(transparent)]
    Mesh(#[from] MeshError),
    #[error("{path}: {source}")]
    Shape { path: PathBuf, source: ShapeError },
    #[error("{0}: another mesh in its folder has the same name")]
    Duplicate(PathBuf),
}

/// The mesh files (.obj, .stl, .ply, any case) directly in `dir`, sorted by name.
///
/// # Errors
/// [`UserMeshError::Io`] when the folder cannot be listed.
pub fn mesh_files(dir: &Path) -> Result<Vec<PathBuf>, UserMeshError> {
    Ok(entries(dir)?.into_iter().filter(|p| is_mesh(p)).collect())
}

/// Whether `path` names a mesh file we read.
fn is_mesh(path: &Path) -> bool {
    path.extension()
        .and_then(|e| e.to_str())
        .is_some_and(|e| matches!(e.to_ascii_lowercase().as_str(), "obj" | "stl" | "ply"))
}

fn entries(dir: &Path) -> Result<Vec<PathBuf>, UserMeshError> {
    let io = |source| UserMeshError::Io {
        path: dir.to_path_buf(),
        source,
    };
    let mut out = Vec::new();
    for entry in std::fs::read_dir(dir).map_err(io)? {
        out.push(entry.map_err(io)?.path());
    }
    // Directory order is the file system's: sort, so the same folder gives the same suite.
    out.sort();
    Ok(out)
}

/// Every mesh under `dir` as a target shape named `<category>_<file stem>`, in category order
/// and by file name within a category; `unit_m` metres per mesh unit (1 for metres, 0.001 for
/// millimetres), `up` the files' up axis.
///
/// # Errors
/// [`UserMeshError`] naming the file or folder: an unreadable folder or mesh, a mesh outside a
/// category folder, an unknown category folder, a category folder without meshes, or a mesh
/// [`Shape::from_mesh`] refuses (no triangles, flat, not the size of a tabletop object).
pub fn load(dir: &Path, unit_m: f32, up: UpAxis) -> Result<Vec<Shape>, UserMeshError> {
    if !(unit_m.is_finite() && unit_m > 0.0) {
        return Err(UserMeshError::Unit {
            path: dir.to_path_buf(),
            unit_m,
        });
    }
    let mut shapes = Vec::new();
    let mut any = false;
    for path in entries(dir)? {
        if !path.is_dir() {
            if is_mesh(&path) {
                return Err(UserMeshError::Loose(path));
            }
            continue;
        }
        let name = path
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default();
        let category: Category = name.parse().map_err(|_| UserMeshError::UnknownCategory {
            path: path.clone(),
            name: name.clone(),
        })?;
        let files = mesh_files(&path)?;
        if files.is_empty() {
            return Err(UserMeshError::Empty(path));
        }
        for file in files {
            let mut mesh = Mesh::read(&file)?;
            if unit_m != 1.0 {
                mesh.map_vertices(|v| v * unit_m);
            }
            let stem = file
                .file_stem()
                .map(|s| s.to_string_lossy().into_owned())
                .unwrap_or_default();
            let shape = Shape::from_mesh(category, format!("{category}_{stem}"), mesh, up)
                .map_err(|source| UserMeshError::Shape {
                    path: file.clone(),
                    source,
                })?;
            if shapes.iter().any(|s: &Shape| s.name == shape.name) {
                return Err(UserMeshError::Duplicate(file));
            }
            shapes.push(shape);
            any = true;
        }
    }
    if !any {
        return Err(UserMeshError::Empty(dir.to_path_buf()));
    }
    shapes.sort_by_key(|s| s.category.index());
    Ok(shapes)
}
