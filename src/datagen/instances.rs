//! The shapes training data is made from: procedural split instances or a user's meshes.

use crate::Category;
use crate::mesh::{Mesh, MeshSdf, UpAxis};
use crate::world::shapes::{self, Distractor, Shape, Split};
use nalgebra::Point3;
use std::path::Path;

/// Where an instance's signed distance comes from.
enum SdfSource {
    Procedural(Box<Shape>),
    Distractor(Box<Distractor>),
    Mesh(Box<MeshSdf>),
}

/// One training shape: canonical mesh (box centred, y up, diagonal 1), real size, SDF.
pub struct TrainingShape {
    pub name: String,
    pub mesh: Mesh,
    pub size_m: f32,
    sdf: SdfSource,
}

impl TrainingShape {
    /// A procedural instance.
    pub fn procedural(shape: Shape) -> Self {
        TrainingShape {
            name: shape.name.clone(),
            mesh: shape.mesh.clone(),
            size_m: shape.size_m,
            sdf: SdfSource::Procedural(Box::new(shape)),
        }
    }

    /// A clutter object.
    pub fn distractor(d: Distractor) -> Self {
        TrainingShape {
            name: d.name.clone(),
            mesh: d.mesh.clone(),
            size_m: d.size_m,
            sdf: SdfSource::Distractor(Box::new(d)),
        }
    }

    /// Signed distance in the canonical frame, negative inside.
    pub fn sdf(&self, p: &Point3<f32>) -> f32 {
        match &self.sdf {
            SdfSource::Procedural(s) => s.sdf(p),
            SdfSource::Distractor(d) => d.sdf(p),
            SdfSource::Mesh(m) => m.distance(p),
        }
    }
}

/// The `count` instances of a procedural split of `category`.
pub fn split(category: Category, split: Split, count: usize) -> Vec<TrainingShape> {
    (0..count)
        .map(|i| TrainingShape::procedural(shapes::instance(category, split, i)))
        .collect()
}

/// Every OBJ/PLY/STL file in `dir` (sorted by name), normalised into the canonical frame with
/// `up` as the up axis; each keeps its original box diagonal as its size unless `size_m` is
/// given.
///
/// # Errors
/// An unreadable folder, a malformed or open mesh (the error names the file), or no meshes.
pub fn user_meshes(
    dir: &Path,
    up: UpAxis,
    size_m: Option<f32>,
) -> crate::Result<Vec<TrainingShape>> {
    let paths =
        crate::world::user_meshes::mesh_files(dir).map_err(crate::world::WorldError::from)?;
    if paths.is_empty() {
        return Err(crate::Error::Usage(format!(
            "{}: no .obj, .ply or .stl meshes found",
            dir.display()
        )));
    }
    let mut out = Vec::with_capacity(paths.len());
    for p in paths {
        let mut mesh = Mesh::read(&p)?;
        let norm = mesh.normalize_to_canonical(up)?;
        let sdf = MeshSdf::new(&mesh)?;
        out.push(TrainingShape {
            name: p
                .file_stem()
                .map(|s| s.to_string_lossy().into_owned())
                .unwrap_or_default(),
            size_m: size_m.unwrap_or(norm.original_diagonal),
            mesh,
            sdf: SdfSource::Mesh(Box::new(sdf)),
        });
    }
    Ok(out)
}
