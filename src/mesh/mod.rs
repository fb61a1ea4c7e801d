//! Triangle meshes: the shared in-memory type, reading OBJ, PLY (ASCII and binary) and STL,
//! writing PLY and OBJ, normalising into the NOCS canonical frame, a signed distance for
//! closed meshes, their simplification into levels of detail for crops, and the depth
//! rasteriser ([`render`]). The tracker needs them (codebook renders, decoded shapes), the
//! synthetic world builds on them.
//!
//! The readers take the whole input into memory and parse it from a byte slice; every malformed
//! input, truncated or garbage, ends in [`MeshError::Malformed`] naming the file and the place
//! (line number for text, element number for binary), never in a panic.

mod lod;
mod obj;
mod ply;
pub mod render;
mod sdf;
mod simplify;
mod stl;
mod text;

use std::io::{Read, Write};
use std::path::Path;

use nalgebra::{Point3, UnitQuaternion, Vector3};

pub use lod::{LOD_MAX_ERROR_PX, LodLevel, LodMesh};
pub use ply::PlyFormat;
pub use sdf::MeshSdf;
pub use simplify::{Simplified, SimplifyLimits, simplify, simplify_levels};

/// An indexed triangle mesh. Triangles are counter-clockwise seen from outside (outward normals
/// by the right-hand rule), and index `vertices`.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Mesh {
    /// Corner positions, in the mesh's units (canonical or metres).
    pub vertices: Vec<Point3<f32>>,
    /// Indices into `vertices`, three per triangle.
    pub triangles: Vec<[u32; 3]>,
}

/// Which axis of a user's mesh points up, to be mapped onto the canonical +Y.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum UpAxis {
    /// +X is up.
    PosX,
    /// −X is up.
    NegX,
    /// +Y is up (already canonical).
    PosY,
    /// −Y is up.
    NegY,
    /// +Z is up (most CAD and Blender exports).
    PosZ,
    /// −Z is up.
    NegZ,
}

impl UpAxis {
    /// All six axes.
    pub const ALL: [UpAxis; 6] = [
        UpAxis::PosX,
        UpAxis::NegX,
        UpAxis::PosY,
        UpAxis::NegY,
        UpAxis::PosZ,
        UpAxis::NegZ,
    ];

    /// The unit vector of this axis in the mesh's own frame.
    pub fn vector(self) -> Vector3<f32> {
        match self {
            UpAxis::PosX => Vector3::x(),
            UpAxis::NegX => -Vector3::x(),
            UpAxis::PosY => Vector3::y(),
            UpAxis::NegY => -Vector3::y(),
            UpAxis::PosZ => Vector3::z(),
            UpAxis::NegZ => -Vector3::z(),
        }
    }

    /// The proper rotation (determinant +1, so handedness is kept) that takes this axis to +Y.
    ///
    /// It is a quarter or half turn about a coordinate axis: ±Z up turns about X (the usual
    /// Z-up → Y-up conversion, `(x, y, z) → (x, z, −y)` for +Z), ±X up turns about Z, −Y up is a
    /// half turn about X.
    pub fn to_y_up(self) -> UnitQuaternion<f32> {
        use std::f32::consts::{FRAC_PI_2, PI};
        match self {
            UpAxis::PosY => UnitQuaternion::identity(),
            UpAxis::NegY => UnitQuaternion::from_axis_angle(&Vector3::x_axis(), PI),
            UpAxis::PosZ => UnitQuaternion::from_axis_angle(&Vector3::x_axis(), -FRAC_PI_2),
            UpAxis::NegZ => UnitQuaternion::from_axis_angle(&Vector3::x_axis(), FRAC_PI_2),
            UpAxis::PosX => UnitQuaternion::from_axis_angle(&Vector3::z_axis(), FRAC_PI_2),
            UpAxis::NegX => UnitQuaternion::from_axis_angle(&Vector3::z_axis(), -FRAC_PI_2),
        }
    }
}

impl std::str::FromStr for UpAxis {
    type Err = String;

    /// Parses `x`, `+x`, `-x`, `y`, … (case-insensitive).
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s.trim().to_ascii_lowercase().as_str() {
            "x" | "+x" => Ok(UpAxis::PosX),
            "-x" => Ok(UpAxis::NegX),
            "y" | "+y" => Ok(UpAxis::PosY),
            "-y" => Ok(UpAxis::NegY),
            "z" | "+z" => Ok(UpAxis::PosZ),
            "-z" => Ok(UpAxis::NegZ),
            other => Err(format!(
                "unknown up axis '{other}' (expected one of +x, -x, +y, -y, +z, -z)"
            )),
        }
    }
}

/// A similarity transform `p' = scale · (rotation · p) + translation`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Similarity {
    /// Applied first.
    pub rotation: UnitQuaternion<f32>,
    /// Uniform scale, applied after the rotation.
    pub scale: f32,
    /// Added last, in the output's units.
    pub translation: Vector3<f32>,
}

impl Similarity {
    /// Apply the transform to a point.
    pub fn transform_point(&self, p: &Point3<f32>) -> Point3<f32> {
        Point3::from(self.rotation * p.coords * self.scale + self.translation)
    }

    /// Undo the transform: the point `q` with `transform_point(q) == p`.
    pub fn inverse_transform_point(&self, p: &Point3<f32>) -> Point3<f32> {
        Point3::from(self.rotation.inverse() * ((p.coords - self.translation) / self.scale))
    }
}

/// What [`Mesh::normalize_to_canonical`] did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Normalization {
    /// Maps the mesh's original coordinates to the canonical ones.
    pub canonical_from_original: Similarity,
    /// The tight box diagonal before scaling, in the mesh's own units: the size `s` to give an
    /// `ObjectPose` that places the canonical mesh at its real size (if the file is in metres).
    pub original_diagonal: f32,
}

/// Why a mesh could not be read, written or used.
#[derive(Debug, thiserror::Error)]
pub enum MeshError {
    /// The file could not be opened, read or written.
    #[error("{path}: {source}")]
    Io {
        path: std::path::PathBuf,
        source: std::io::Error,
    },
    /// The file's content is not a mesh we can read; `what` says where and why.
    #[error("{path}: {what}")]
    Malformed {
        path: std::path::PathBuf,
        what: String,
    },
    /// The mesh is not closed and consistently oriented, so it has no inside.
    #[error("mesh is not a closed, consistently oriented surface: {0}")]
    NotClosed(String),
    /// The mesh has no extent (no vertices, all vertices at one point, or a non-finite
    /// coordinate), so it cannot be normalised.
    #[error("mesh has no usable extent: {0}")]
    Degenerate(String),
}

/// A [`MeshError::Malformed`] for `path`.
fn malformed(path: &Path, what: impl Into<String>) -> MeshError {
    MeshError::Malformed {
        path: path.to_path_buf(),
        what: what.into(),
    }
}

/// Read all of `reader`, naming `path` in the error.
fn read_all(reader: impl Read, path: &Path) -> Result<Vec<u8>, MeshError> {
    read_at_most(reader, path, MAX_MESH_BYTES)
}

/// The largest mesh file read: a scan of tens of millions of triangles, far less than memory.
const MAX_MESH_BYTES: u64 = 1 << 30;

/// All of `reader`, unless it holds more than `cap` bytes (a device that never ends, a file
/// that keeps growing): then an error, after reading at most one byte past the cap.
fn read_at_most(reader: impl Read, path: &Path, cap: u64) -> Result<Vec<u8>, MeshError> {
    let mut bytes = Vec::new();
    reader
        .take(cap + 1)
        .read_to_end(&mut bytes)
        .map_err(|source| MeshError::Io {
            path: path.to_path_buf(),
            source,
        })?;
    if bytes.len() as u64 > cap {
        return Err(malformed(path, format!("over {} MiB: not read", cap >> 20)));
    }
    Ok(bytes)
}

/// Final checks shared by the readers: something to draw, indices in range.
fn finish(mesh: Mesh, path: &Path) -> Result<Mesh, MeshError> {
    if mesh.vertices.is_empty() {
        return Err(malformed(path, "empty mesh: no vertices"));
    }
    if mesh.triangles.is_empty() {
        return Err(malformed(path, "empty mesh: no faces"));
    }
    Ok(mesh)
}

impl Mesh {
    /// A mesh from its parts.
    pub fn new(vertices: Vec<Point3<f32>>, triangles: Vec<[u32; 3]>) -> Self {
        Mesh {
            vertices,
            triangles,
        }
    }

    /// The axis-aligned bounds `(min, max)`; `None` for a mesh without vertices.
    pub fn bounds(&self) -> Option<(Point3<f32>, Point3<f32>)> {
        let first = *self.vertices.first()?;
        Some(
            self.vertices
                .iter()
                .fold((first, first), |(lo, hi), p| (lo.inf(p), hi.sup(p))),
        )
    }

    /// Append another mesh (its indices are shifted).
    pub fn append(&mut self, other: &Mesh) {
        let base = self.vertices.len() as u32;
        self.vertices.extend_from_slice(&other.vertices);
        self.triangles.extend(
            other
                .triangles
                .iter()
                .map(|t| [t[0] + base, t[1] + base, t[2] + base]),
        );
    }

    /// Apply `f` to every vertex.
    pub fn map_vertices(&mut self, f: impl Fn(&Point3<f32>) -> Point3<f32>) {
        for v in &mut self.vertices {
            *v = f(v);
        }
    }

    /// Read a mesh file, choosing the format by extension (`.obj`, `.ply`, `.stl`, any case).
    ///
    /// # Errors
    /// [`MeshError::Io`] if the file cannot be read; [`MeshError::Malformed`] for an unknown
    /// extension or content that is not a valid mesh of that format (the message says where).
    pub fn read(path: impl AsRef<Path>) -> Result<Mesh, MeshError> {
        let path = path.as_ref();
        let ext = path
            .extension()
            .and_then(|e| e.to_str())
            .map(|e| e.to_ascii_lowercase())
            .unwrap_or_default();
        let reader: fn(std::fs::File, &Path) -> Result<Mesh, MeshError> = match ext.as_str() {
            "obj" => |f, p| Mesh::read_obj(f, p),
            "ply" => |f, p| Mesh::read_ply(f, p),
            "stl" => |f, p| Mesh::read_stl(f, p),
            _ => {
                return Err(malformed(
                    path,
                    format!("unknown mesh extension '{ext}' (expected .obj, .ply or .stl)"),
                ));
            }
        };
        let file = std::fs::File::open(path).map_err(|source| MeshError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        reader(file, path)
    }

    /// Read a Wavefront OBJ: `v` and `f` records (`v`, `v/vt`, `v//vn`, `v/vt/vn`, negative
    /// relative indices, polygons fan-triangulated); every other record is ignored. `path` only
    /// names the source in errors.
    ///
    /// # Errors
    /// [`MeshError::Malformed`] with the line number for a bad record or index, or for a file
    /// without faces; [`MeshError::Io`] if `reader` fails.
    pub fn read_obj(reader: impl Read, path: impl AsRef<Path>) -> Result<Mesh, MeshError> {
        let path = path.as_ref();
        let bytes = read_all(reader, path)?;
        finish(obj::parse_obj(&bytes, path)?, path)
    }

    /// Read a PLY (ASCII, binary little or big endian): vertex `x, y, z` of any scalar type, and
    /// the face list `vertex_indices` (or `vertex_index`) of any count and index type, polygons
    /// fan-triangulated; other elements and properties are skipped. `path` only names the source
    /// in errors.
    ///
    /// # Errors
    /// [`MeshError::Malformed`] for a bad header (with its line), an unsupported property type,
    /// a truncated body ("truncated: expected N vertices, file ends after M"), an index out of
    /// range or an empty mesh; [`MeshError::Io`] if `reader` fails.
    pub fn read_ply(reader: impl Read, path: impl AsRef<Path>) -> Result<Mesh, MeshError> {
        let path = path.as_ref();
        let bytes = read_all(reader, path)?;
        finish(ply::parse_ply(&bytes, path)?, path)
    }

    /// Read an STL (ASCII or binary). Identical vertex positions are merged, so the result is
    /// indexed and can be closed; triangles that collapse under the merge (two equal corners)
    /// are dropped. `path` only names the source in errors.
    ///
    /// # Errors
    /// [`MeshError::Malformed`] for a truncated binary file, a bad ASCII line (with its number),
    /// a non-finite coordinate or an empty mesh; [`MeshError::Io`] if `reader` fails.
    pub fn read_stl(reader: impl Read, path: impl AsRef<Path>) -> Result<Mesh, MeshError> {
        let path = path.as_ref();
        let bytes = read_all(reader, path)?;
        finish(stl::parse_stl(&bytes, path)?, path)
    }

    /// Write a binary little-endian PLY (`float` x, y, z; `uchar`/`uint` face lists).
    ///
    /// # Errors
    /// [`MeshError::Io`] if the file cannot be created or written.
    pub fn write_ply(&self, path: impl AsRef<Path>) -> Result<(), MeshError> {
        self.write_file(path.as_ref(), |m, w| {
            m.write_ply_to(w, PlyFormat::BinaryLittleEndian)
        })
    }

    /// Write an ASCII PLY; coordinates are printed so that they read back bit for bit.
    ///
    /// # Errors
    /// [`MeshError::Io`] if the file cannot be created or written.
    pub fn write_ply_ascii(&self, path: impl AsRef<Path>) -> Result<(), MeshError> {
        self.write_file(path.as_ref(), |m, w| m.write_ply_to(w, PlyFormat::Ascii))
    }

    /// Write a Wavefront OBJ (`v` and `f` records); coordinates read back bit for bit.
    ///
    /// # Errors
    /// [`MeshError::Io`] if the file cannot be created or written.
    pub fn write_obj(&self, path: impl AsRef<Path>) -> Result<(), MeshError> {
        self.write_file(path.as_ref(), |m, w| m.write_obj_to(w))
    }

    /// Write a PLY in `format` to any writer.
    ///
    /// # Errors
    /// Whatever the writer returns.
    pub fn write_ply_to(&self, w: impl Write, format: PlyFormat) -> std::io::Result<()> {
        ply::write_ply(self, w, format)
    }

    /// Write a Wavefront OBJ to any writer.
    ///
    /// # Errors
    /// Whatever the writer returns.
    pub fn write_obj_to(&self, w: impl Write) -> std::io::Result<()> {
        obj::write_obj(self, w)
    }

    fn write_file(
        &self,
        path: &Path,
        write: impl FnOnce(&Mesh, &mut std::io::BufWriter<std::fs::File>) -> std::io::Result<()>,
    ) -> Result<(), MeshError> {
        let io_err = |source| MeshError::Io {
            path: path.to_path_buf(),
            source,
        };
        let file = std::fs::File::create(path).map_err(io_err)?;
        let mut w = std::io::BufWriter::new(file);
        write(self, &mut w).map_err(io_err)?;
        w.flush().map_err(io_err)
    }

    /// Check that the mesh is a closed, consistently oriented 2-manifold without degenerate
    /// triangles: every directed edge `a→b` has exactly one opposite `b→a`, the triangles
    /// around every vertex form one fan, and every triangle has three distinct, finite corners
    /// and a non-zero area. Only then does the mesh have a well-defined inside (and
    /// [`MeshSdf`] a correct sign).
    ///
    /// # Errors
    /// [`MeshError::NotClosed`] saying how many indices out of range, degenerate triangles,
    /// boundary edges, non-manifold (or inconsistently oriented) edges and non-manifold
    /// vertices there are, with one example of each.
    pub fn check_closed(&self) -> Result<(), MeshError> {
        self.closed_edge_opposites().map(|_| ())
    }

    /// [`Mesh::check_closed`], returning for every corner `3·t + k` (the directed edge
    /// `triangles[t][k] → triangles[t][(k + 1) % 3]`) the corner of its opposite edge.
    fn closed_edge_opposites(&self) -> Result<Vec<u32>, MeshError> {
        let n_vertices = self.vertices.len();
        if self.triangles.is_empty() {
            return Err(MeshError::NotClosed("the mesh has no triangles".into()));
        }
        if self.triangles.len() > (u32::MAX / 3) as usize {
            return Err(MeshError::NotClosed(format!(
                "{} triangles is more than this check supports",
                self.triangles.len()
            )));
        }
        let mut problems = Vec::new();

        // Indices and degenerate triangles.
        let mut out_of_range = (0usize, None);
        let mut degenerate = (0usize, None);
        for (t, tri) in self.triangles.iter().enumerate() {
            if let Some(&i) = tri.iter().find(|&&i| i as usize >= n_vertices) {
                out_of_range.0 += 1;
                out_of_range.1.get_or_insert((t, i));
                continue;
            }
            if !triangle_is_proper(self, tri) {
                degenerate.0 += 1;
                degenerate.1.get_or_insert(t);
            }
        }
        if let (n, Some((t, i))) = out_of_range {
            problems.push(format!(
                "{n} triangles index vertices out of range (e.g. triangle {t} uses vertex {i} of {n_vertices})"
            ));
        }
        if let (n, Some(t)) = degenerate {
            let [a, b, c] = self.triangles[t];
            problems.push(format!(
                "{n} degenerate triangles (repeated corner, zero area or non-finite coordinate; e.g. triangle {t} = [{a}, {b}, {c}])"
            ));
        }
        if !problems.is_empty() {
            return Err(MeshError::NotClosed(problems.join("; ")));
        }

        // Directed edges, sorted by (from, to); the corner id rides along.
        let edge_key = |t: usize, k: usize| -> u64 {
            let tri = self.triangles[t];
            (u64::from(tri[k]) << 32) | u64::from(tri[(k + 1) % 3])
        };
        let mut edges: Vec<(u64, u32)> = (0..self.triangles.len())
            .flat_map(|t| (0..3).map(move |k| (t, k)))
            .map(|(t, k)| (edge_key(t, k), (3 * t + k) as u32))
            .collect();
        edges.sort_unstable();
        let count_of = |key: u64| -> (usize, usize) {
            let start = edges.partition_point(|e| e.0 < key);
            let end = edges.partition_point(|e| e.0 <= key);
            (start, end - start)
        };
        let mut opposite = vec![u32::MAX; edges.len()];
        let mut boundary = (0usize, None);
        let mut non_manifold = (0usize, None);
        let mut i = 0;
        while i < edges.len() {
            let key = edges[i].0;
            let mut j = i + 1;
            while j < edges.len() && edges[j].0 == key {
                j += 1;
            }
            let (from, to) = ((key >> 32) as u32, key as u32);
            let (start, count) = count_of((u64::from(to) << 32) | u64::from(from));
            if j - i > 1 || count > 1 {
                non_manifold.0 += 1;
                non_manifold
                    .1
                    .get_or_insert((from, to, j - i, count, edges[i].1 / 3));
            } else if count == 0 {
                boundary.0 += 1;
                boundary.1.get_or_insert((from, to, edges[i].1 / 3));
            } else {
                opposite[edges[i].1 as usize] = edges[start].1;
            }
            i = j;
        }
        if let (n, Some((a, b, t))) = boundary {
            problems.push(format!(
                "{n} boundary edges (e.g. edge {a}→{b} of triangle {t} has no opposite edge {b}→{a})"
            ));
        }
        if let (n, Some((a, b, same, opp, t))) = non_manifold {
            problems.push(format!(
                "{n} non-manifold or inconsistently oriented edges (e.g. edge {a}→{b} of triangle {t} is used {same} times and {b}→{a} {opp} times)"
            ));
        }
        if !problems.is_empty() {
            return Err(MeshError::NotClosed(problems.join("; ")));
        }

        // Vertex fans: around vertex v, each triangle (v, b, c) links b → c; with every edge
        // paired these links form cycles, and a manifold vertex has exactly one.
        let mut corners: Vec<(u32, u32, u32)> = self
            .triangles
            .iter()
            .flat_map(|t| (0..3).map(move |k| (t[k], t[(k + 1) % 3], t[(k + 2) % 3])))
            .collect();
        corners.sort_unstable();
        let mut bad_vertices = (0usize, None);
        let mut i = 0;
        while i < corners.len() {
            let v = corners[i].0;
            let mut j = i + 1;
            while j < corners.len() && corners[j].0 == v {
                j += 1;
            }
            let fan = &corners[i..j];
            // `fan` is sorted by `next`; follow next → prev links from the first one.
            let start = fan[0].1;
            let mut at = start;
            let mut steps = 0;
            loop {
                steps += 1;
                let Ok(k) = fan.binary_search_by(|c| c.1.cmp(&at)) else {
                    break;
                };
                at = fan[k].2;
                if at == start || steps > fan.len() {
                    break;
                }
            }
            if steps != fan.len() {
                bad_vertices.0 += 1;
                bad_vertices.1.get_or_insert(v);
            }
            i = j;
        }
        if let (n, Some(v)) = bad_vertices {
            return Err(MeshError::NotClosed(format!(
                "{n} non-manifold vertices (e.g. the triangles around vertex {v} form more than one fan)"
            )));
        }
        Ok(opposite)
    }

    /// Map the mesh into the NOCS canonical frame: rotate so that `up` becomes +Y (a proper
    /// rotation, see [`UpAxis::to_y_up`]), centre the tight axis-aligned box at the origin and
    /// scale it to box diagonal 1. Returns the applied map and the original diagonal.
    ///
    /// # Errors
    /// [`MeshError::Degenerate`] if the mesh has no vertices, a non-finite coordinate, or all
    /// its vertices at one point; the mesh is then left unchanged.
    pub fn normalize_to_canonical(&mut self, up: UpAxis) -> Result<Normalization, MeshError> {
        let rotation = up.to_y_up();
        if self.vertices.is_empty() {
            return Err(MeshError::Degenerate("no vertices".into()));
        }
        if let Some(i) = self
            .vertices
            .iter()
            .position(|p| !p.coords.iter().all(|c| c.is_finite()))
        {
            return Err(MeshError::Degenerate(format!(
                "vertex {i} has a non-finite coordinate"
            )));
        }
        // The rotation permutes and negates axes, so the rotated box is the box of the rotated
        // vertices; compute it in f64 so the centre and diagonal do not depend on rounding.
        let first = rotation * self.vertices[0].coords;
        let (mut lo, mut hi) = (first.cast::<f64>(), first.cast::<f64>());
        for p in &self.vertices {
            let q = (rotation * p.coords).cast::<f64>();
            lo = lo.inf(&q);
            hi = hi.sup(&q);
        }
        let diagonal = (hi - lo).norm();
        if !(diagonal > 0.0 && diagonal.is_finite()) {
            return Err(MeshError::Degenerate(format!(
                "all vertices lie at one point (box diagonal {diagonal})"
            )));
        }
        let centre = (lo + hi) * 0.5;
        let scale = 1.0 / diagonal;
        let map = Similarity {
            rotation,
            scale: scale as f32,
            translation: (-centre * scale).cast::<f32>(),
        };
        for p in &mut self.vertices {
            let q = (rotation * p.coords).cast::<f64>();
            *p = Point3::from(((q - centre) * scale).cast::<f32>());
        }
        Ok(Normalization {
            canonical_from_original: map,
            original_diagonal: diagonal as f32,
        })
    }
}

/// Whether triangle `tri` (indices in range) has three distinct finite corners and non-zero
/// area. The area test is relative: twice the area must exceed `1e-12 ×` the longest edge
/// squared, i.e. the triangle's height is more than a millionth of a millionth of its longest
/// edge. In f64 the cross product of f32 coordinates is near exact, so this only rejects
/// triangles that are truly collinear.
fn triangle_is_proper(mesh: &Mesh, tri: &[u32; 3]) -> bool {
    let [a, b, c] = *tri;
    if a == b || b == c || c == a {
        return false;
    }
    let p = |i: u32| mesh.vertices[i as usize].coords.cast::<f64>();
    let (pa, pb, pc) = (p(a), p(b), p(c));
    if !(pa.iter().chain(pb.iter()).chain(pc.iter())).all(|x| x.is_finite()) {
        return false;
    }
    let longest_sq = (pb - pa)
        .norm_squared()
        .max((pc - pb).norm_squared())
        .max((pa - pc).norm_squared());
    let twice_area = (pb - pa).cross(&(pc - pa)).norm();
    twice_area > 1e-12 * longest_sq
}

/// The path of `path` for messages when a reader has no file (e.g. `"<memory>"`).
#[cfg(test)]
fn mem_path() -> std::path::PathBuf {
    std::path::PathBuf::from("<memory>")
}

#[cfg(test)]
pub(crate) mod test_shapes {
    //! Small meshes for the tests of this module and of the renderer.
    use super::Mesh;
    use nalgebra::Point3;

    /// The axis-aligned box `[-hx, hx] × [-hy, hy] × [-hz, hz]`, 8 vertices, 12 outward CCW
    /// triangles.
    pub fn cuboid(hx: f32, hy: f32, hz: f32) -> Mesh {
        let v = |x: f32, y: f32, z: f32| Point3::new(x * hx, y * hy, z * hz);
        let vertices = vec![
            v(-1.0, -1.0, -1.0),
            v(1.0, -1.0, -1.0),
            v(1.0, 1.0, -1.0),
            v(-1.0, 1.0, -1.0),
            v(-1.0, -1.0, 1.0),
            v(1.0, -1.0, 1.0),
            v(1.0, 1.0, 1.0),
            v(-1.0, 1.0, 1.0),
        ];
        let quads = [
            [0, 3, 2, 1], // z = -1
            [4, 5, 6, 7], // z = +1
            [0, 1, 5, 4], // y = -1
            [3, 7, 6, 2], // y = +1
            [0, 4, 7, 3], // x = -1
            [1, 2, 6, 5], // x = +1
        ];
        let triangles = quads
            .iter()
            .flat_map(|q| [[q[0], q[1], q[2]], [q[0], q[2], q[3]]])
            .collect();
        Mesh::new(vertices, triangles)
    }

    /// A UV sphere of radius `r` with `rings` latitude bands and `segments` longitude sectors:
    /// `2 + (rings − 1)·segments` vertices, `2·(rings − 1)·segments` triangles, closed.
    pub fn uv_sphere(r: f32, rings: u32, segments: u32) -> Mesh {
        let mut vertices = vec![Point3::new(0.0, r, 0.0)];
        for i in 1..rings {
            let theta = std::f64::consts::PI * f64::from(i) / f64::from(rings);
            for j in 0..segments {
                let phi = 2.0 * std::f64::consts::PI * f64::from(j) / f64::from(segments);
                let (st, ct) = theta.sin_cos();
                let (sp, cp) = phi.sin_cos();
                vertices.push(Point3::new(
                    (f64::from(r) * st * cp) as f32,
                    (f64::from(r) * ct) as f32,
                    (f64::from(r) * st * sp) as f32,
                ));
            }
        }
        vertices.push(Point3::new(0.0, -r, 0.0));
        let bottom = vertices.len() as u32 - 1;
        let ring = |i: u32, j: u32| 1 + (i - 1) * segments + j % segments;
        let mut triangles = Vec::new();
        for j in 0..segments {
            triangles.push([0, ring(1, j + 1), ring(1, j)]);
            triangles.push([bottom, ring(rings - 1, j), ring(rings - 1, j + 1)]);
        }
        for i in 1..rings - 1 {
            for j in 0..segments {
                let (a, b) = (ring(i, j), ring(i, j + 1));
                let (c, d) = (ring(i + 1, j), ring(i + 1, j + 1));
                triangles.push([a, b, d]);
                triangles.push([a, d, c]);
            }
        }
        Mesh::new(vertices, triangles)
    }

    /// A torus around the y axis (major radius `big_r`, tube radius `r`), `n_major × n_minor`
    /// quads, closed and outward.
    pub fn torus(big_r: f32, r: f32, n_major: u32, n_minor: u32) -> Mesh {
        let mut vertices = Vec::new();
        for i in 0..n_major {
            let phi = 2.0 * std::f64::consts::PI * f64::from(i) / f64::from(n_major);
            for j in 0..n_minor {
                let theta = 2.0 * std::f64::consts::PI * f64::from(j) / f64::from(n_minor);
                let rho = f64::from(big_r) + f64::from(r) * theta.cos();
                vertices.push(Point3::new(
                    (rho * phi.cos()) as f32,
                    (f64::from(r) * theta.sin()) as f32,
                    (rho * phi.sin()) as f32,
                ));
            }
        }
        let id = |i: u32, j: u32| (i % n_major) * n_minor + j % n_minor;
        let mut triangles = Vec::new();
        for i in 0..n_major {
            for j in 0..n_minor {
                let (a, b) = (id(i, j), id(i + 1, j));
                let (c, d) = (id(i, j + 1), id(i + 1, j + 1));
                triangles.push([a, c, d]);
                triangles.push([a, d, b]);
            }
        }
        Mesh::new(vertices, triangles)
    }
}

#[cfg(test)]
mod tests {
    use super::test_shapes::*;
    use super::*;

    fn bytes_obj(m: &Mesh) -> Vec<u8> {
        let mut out = Vec::new();
        m.write_obj_to(&mut out).unwrap();
        out
    }

    fn bytes_ply(m: &Mesh, f: PlyFormat) -> Vec<u8> {
        let mut out = Vec::new();
        m.write_ply_to(&mut out, f).unwrap();
        out
    }

    #[test]
    fn test_shapes_are_closed() {
        cuboid(0.5, 0.5, 0.5).check_closed().unwrap();
        uv_sphere(1.0, 12, 24).check_closed().unwrap();
        torus(1.0, 0.3, 24, 12).check_closed().unwrap();
    }

    #[test]
    fn open_mesh_reports_boundary_edges() {
        let mut m = cuboid(0.5, 0.5, 0.5);
        m.triangles.pop();
        let err = m.check_closed().unwrap_err().to_string();
        assert!(err.contains("3 boundary edges"), "{err}");
        assert!(err.contains("has no opposite"), "{err}");
    }

    #[test]
    fn flipped_triangle_reports_orientation() {
        let mut m = cuboid(0.5, 0.5, 0.5);
        m.triangles[0].swap(1, 2);
        let err = m.check_closed().unwrap_err().to_string();
        assert!(err.contains("inconsistently oriented"), "{err}");
    }

    #[test]
    fn degenerate_and_out_of_range_triangles_are_reported() {
        let mut m = cuboid(0.5, 0.5, 0.5);
        m.triangles.push([0, 0, 1]);
        let err = m.check_closed().unwrap_err().to_string();
        assert!(err.contains("1 degenerate triangles"), "{err}");
        let mut m = cuboid(0.5, 0.5, 0.5);
        m.triangles.push([0, 1, 99]);
        let err = m.check_closed().unwrap_err().to_string();
        assert!(err.contains("vertex 99 of 8"), "{err}");
        // Collinear corners: zero area.
        let mut m = cuboid(0.5, 0.5, 0.5);
        m.vertices.push(Point3::new(0.0, -0.5, -0.5));
        m.triangles.push([0, 8, 1]);
        let err = m.check_closed().unwrap_err().to_string();
        assert!(err.contains("degenerate"), "{err}");
    }

    #[test]
    fn two_cubes_sharing_a_vertex_are_non_manifold() {
        let mut m = cuboid(0.5, 0.5, 0.5);
        let mut other = cuboid(0.5, 0.5, 0.5);
        other.map_vertices(|p| p + Vector3::new(1.0, 1.0, 1.0));
        // Glue other's vertex 0 (at (0.5, 0.5, 0.5)) onto m's vertex 6.
        let base = m.vertices.len() as u32;
        m.vertices.extend_from_slice(&other.vertices[1..]);
        m.triangles.extend(
            other
                .triangles
                .iter()
                .map(|t| t.map(|i| if i == 0 { 6 } else { base + i - 1 })),
        );
        let err = m.check_closed().unwrap_err().to_string();
        assert!(err.contains("1 non-manifold vertices"), "{err}");
        assert!(err.contains("vertex 6"), "{err}");
    }

    #[test]
    fn obj_round_trip_is_exact() {
        let mut m = uv_sphere(0.37, 7, 11);
        m.map_vertices(|p| p * std::f32::consts::PI);
        let back = Mesh::read_obj(&bytes_obj(&m)[..], mem_path()).unwrap();
        assert_eq!(back, m);
    }

    #[test]
    fn ply_round_trips_are_exact() {
        let mut m = torus(0.4, 0.1, 9, 5);
        m.map_vertices(|p| p * 1.234_567);
        for f in [PlyFormat::Ascii, PlyFormat::BinaryLittleEndian] {
            let back = Mesh::read_ply(&bytes_ply(&m, f)[..], mem_path()).unwrap();
            assert_eq!(back, m, "{f:?}");
        }
    }

    #[test]
    fn files_round_trip_through_read() {
        let m = cuboid(0.1, 0.2, 0.3);
        let dir = std::env::temp_dir().join(format!("icaps-mesh-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let (obj, ply, ply_ascii) = (dir.join("a.OBJ"), dir.join("b.ply"), dir.join("c.Ply"));
        m.write_obj(&obj).unwrap();
        m.write_ply(&ply).unwrap();
        m.write_ply_ascii(&ply_ascii).unwrap();
        for p in [&obj, &ply, &ply_ascii] {
            assert_eq!(Mesh::read(p).unwrap(), m, "{}", p.display());
        }
        let err = Mesh::read(dir.join("x.off")).unwrap_err().to_string();
        assert!(err.contains("unknown mesh extension 'off'"), "{err}");
        let err = Mesh::read(dir.join("missing.stl")).unwrap_err();
        assert!(matches!(err, MeshError::Io { .. }), "{err}");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn fixtures_read_and_agree() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures");
        let names = [
            "tetra.obj",
            "tetra_ascii.ply",
            "tetra_be.ply",
            "tetra_ascii.stl",
            "tetra_binary.stl",
        ];
        let meshes: Vec<Mesh> = names
            .iter()
            .map(|n| Mesh::read(dir.join(n)).unwrap())
            .collect();
        for (name, m) in names.iter().zip(&meshes) {
            assert_eq!(m.vertices.len(), 4, "{name}");
            assert_eq!(m.triangles.len(), 4, "{name}");
            m.check_closed().unwrap_or_else(|e| panic!("{name}: {e}"));
            // Same vertex set and same oriented triangles, up to the vertex order.
            let canon = |m: &Mesh| {
                let mut tris: Vec<[[u32; 3]; 3]> = m
                    .triangles
                    .iter()
                    .map(|t| {
                        let c = t.map(|i| m.vertices[i as usize].coords.map(|x| x.to_bits()));
                        let mut r = [c[0].into(), c[1].into(), c[2].into()];
                        // rotate so the smallest corner comes first (keeps orientation)
                        let k = (0..3).min_by_key(|&k| r[k]).unwrap();
                        r.rotate_left(k);
                        r
                    })
                    .collect();
                tris.sort();
                tris
            };
            assert_eq!(canon(m), canon(&meshes[0]), "{name}");
        }
    }

    #[test]
    fn a_mesh_stream_that_never_ends_is_cut_at_the_cap() {
        let e = read_at_most(std::io::repeat(b'v'), &mem_path(), 4 << 20).unwrap_err();
        assert!(e.to_string().contains("over 4 MiB: not read"), "{e}");
        let ok = read_at_most(&b"ply"[..], &mem_path(), 4 << 20).unwrap();
        assert_eq!(ok, b"ply");
    }

    /// Every reader on every prefix, on byte corruptions and on random garbage: an error or a
    /// mesh, never a panic; and a strict prefix of a binary file is always an error.
    #[test]
    fn truncated_and_garbage_inputs_never_panic() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures");
        let sphere = uv_sphere(1.0, 4, 5);
        let mut inputs: Vec<(&str, Vec<u8>, bool)> = vec![
            ("obj", bytes_obj(&sphere), false),
            ("ply", bytes_ply(&sphere, PlyFormat::Ascii), false),
            (
                "ply",
                bytes_ply(&sphere, PlyFormat::BinaryLittleEndian),
                true,
            ),
            ("ply", bytes_ply(&sphere, PlyFormat::BinaryBigEndian), true),
        ];
        for (name, binary) in [
            ("tetra.obj", false),
            ("tetra_ascii.ply", false),
            ("tetra_be.ply", true),
            ("tetra_ascii.stl", false),
            ("tetra_binary.stl", true),
        ] {
            let ext = &name[name.len() - 3..];
            inputs.push((ext, std::fs::read(dir.join(name)).unwrap(), binary));
        }
        let parse = |ext: &str, b: &[u8]| match ext {
            "obj" => Mesh::read_obj(b, mem_path()),
            "ply" => Mesh::read_ply(b, mem_path()),
            _ => Mesh::read_stl(b, mem_path()),
        };
        let mut rng = crate::rng::Rng::new(99);
        for (ext, bytes, binary) in &inputs {
            assert!(parse(ext, bytes).is_ok(), "{ext}");
            for n in 0..bytes.len() {
                let r = parse(ext, &bytes[..n]);
                if *binary {
                    let e = r.unwrap_err();
                    assert!(
                        matches!(e, MeshError::Malformed { .. }),
                        "{ext} [..{n}]: {e}"
                    );
                }
            }
            for _ in 0..300 {
                let mut b = bytes.clone();
                for _ in 0..1 + rng.below(4) {
                    let i = rng.below(b.len());
                    b[i] = rng.below(256) as u8;
                }
                let _ = parse(ext, &b);
            }
        }
        for _ in 0..300 {
            let n = rng.below(400);
            let mut b: Vec<u8> = (0..n).map(|_| rng.below(256) as u8).collect();
            for ext in ["obj", "ply", "stl"] {
                let _ = parse(ext, &b);
            }
            // Garbage after a plausible header.
            let mut g = b"ply\nformat binary_little_endian 1.0\nelement vertex 7\nproperty float x\nproperty float y\nproperty float z\nelement face 3\nproperty list uint int vertex_indices\nend_header\n".to_vec();
            g.extend_from_slice(&b);
            b = g;
            let _ = parse("ply", &b);
        }
        // Absurd counts in a tiny file: an error, without trying to allocate for them.
        let huge = b"ply\nformat binary_little_endian 1.0\nelement vertex 4000000000\nproperty float x\nproperty float y\nproperty float z\nend_header\n\0\0\0";
        let e = parse("ply", huge).unwrap_err().to_string();
        assert!(
            e.contains("truncated: expected 4000000000 vertices, file ends after 0"),
            "{e}"
        );
        let e = parse("ply", b"ply\nformat ascii 1.0\nelement junk 18446744073709551615\nelement vertex 0\nproperty float x\nproperty float y\nproperty float z\nend_header\n").unwrap_err().to_string();
        assert!(e.contains("empty mesh: no vertices"), "{e}");
        let mut stl = vec![0u8; 84];
        stl[80..84].copy_from_slice(&u32::MAX.to_le_bytes());
        let e = parse("stl", &stl).unwrap_err().to_string();
        assert!(
            e.contains("truncated: expected 4294967295 triangles, file ends after 0"),
            "{e}"
        );
    }

    #[test]
    fn normalize_maps_up_axis_to_y_and_box_to_unit_diagonal() {
        for up in UpAxis::ALL {
            // A box elongated along `up`, off-centre.
            let e = up.vector().abs() * 3.0 + Vector3::new(1.0, 1.0, 1.0);
            let mut m = cuboid(e.x, e.y, e.z);
            m.map_vertices(|p| p + Vector3::new(5.0, -2.0, 7.0));
            let original = m.clone();
            let n = m.normalize_to_canonical(up).unwrap();
            let r = up.to_y_up();
            assert!((r * up.vector() - Vector3::y()).norm() < 1e-6, "{up:?}");
            assert!((r.to_rotation_matrix().matrix().determinant() - 1.0).abs() < 1e-6);
            let (lo, hi) = m.bounds().unwrap();
            assert!(
                ((hi - lo).norm() - 1.0).abs() < 1e-6,
                "{up:?}: unit diagonal"
            );
            assert!((lo.coords + hi.coords).norm() < 1e-6, "{up:?}: centred");
            // The long side is now y.
            let ext = hi - lo;
            assert!(ext.y > ext.x && ext.y > ext.z, "{up:?}: {ext:?}");
            let expected_diag = 2.0 * e.norm();
            assert!((n.original_diagonal - expected_diag).abs() < 1e-5);
            for (p, q) in original.vertices.iter().zip(&m.vertices) {
                let mapped = n.canonical_from_original.transform_point(p);
                assert!((mapped - q).norm() < 1e-6, "{up:?}");
                let back = n.canonical_from_original.inverse_transform_point(q);
                assert!((back - p).norm() < 1e-5, "{up:?}");
            }
        }
        let mut flat = Mesh::new(vec![Point3::new(1.0, 1.0, 1.0); 3], vec![[0, 1, 2]]);
        let err = flat.normalize_to_canonical(UpAxis::PosY).unwrap_err();
        assert!(err.to_string().contains("one point"), "{err}");
        assert!("+Z".parse::<UpAxis>() == Ok(UpAxis::PosZ));
        assert!("-x".parse::<UpAxis>() == Ok(UpAxis::NegX));
        assert!("w".parse::<UpAxis>().is_err());
    }
}
