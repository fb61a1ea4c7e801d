//! Wavefront OBJ: `v` and `f` records in, `v` and `f` records out.

use std::io::Write;
use std::path::Path;

use nalgebra::Point3;

use super::text::{lines, parse, show, tokens};
use super::{Mesh, MeshError, malformed};

/// Parse OBJ text. Faces may use `v`, `v/vt`, `v//vn` or `v/vt/vn` and negative (relative)
/// indices, which must refer to vertices defined before the face, as the format says; polygons
/// are fan-triangulated; every record other than `v` and `f` is ignored.
pub(super) fn parse_obj(bytes: &[u8], path: &Path) -> Result<Mesh, MeshError> {
    let mut mesh = Mesh::default();
    let mut polygon: Vec<u32> = Vec::new();
    for (line_no, line) in lines(bytes) {
        let line = line.split(|&b| b == b'#').next().unwrap_or(line);
        let mut toks = tokens(line);
        match toks.next() {
            Some(b"v") => {
                let mut xyz = [0.0f32; 3];
                for (k, c) in xyz.iter_mut().enumerate() {
                    let tok = toks.next().ok_or_else(|| {
                        malformed(
                            path,
                            format!("line {line_no}: vertex has {k} coordinates, expected 3"),
                        )
                    })?;
                    *c = parse::<f32>(tok).filter(|x| x.is_finite()).ok_or_else(|| {
                        malformed(
                            path,
                            format!("line {line_no}: bad vertex coordinate '{}'", show(tok)),
                        )
                    })?;
                }
                if mesh.vertices.len() >= u32::MAX as usize {
                    return Err(malformed(
                        path,
                        format!("line {line_no}: more than {} vertices", u32::MAX),
                    ));
                }
                mesh.vertices.push(Point3::from(xyz));
            }
            Some(b"f") => {
                polygon.clear();
                let n = mesh.vertices.len() as i64;
                for tok in toks {
                    let index_tok = tok.split(|&b| b == b'/').next().unwrap_or(tok);
                    let i: i64 = parse(index_tok).ok_or_else(|| {
                        malformed(
                            path,
                            format!("line {line_no}: bad face vertex '{}'", show(tok)),
                        )
                    })?;
                    // 1-based from the start, or negative from the latest vertex (-1 = last).
                    let resolved = if i > 0 { i - 1 } else { n + i };
                    if i == 0 || resolved < 0 || resolved >= n {
                        return Err(malformed(
                            path,
                            format!(
                                "line {line_no}: vertex index {i} out of range ({n} vertices defined so far)"
                            ),
                        ));
                    }
                    polygon.push(resolved as u32);
                }
                if polygon.len() < 3 {
                    return Err(malformed(
                        path,
                        format!(
                            "line {line_no}: face has {} vertices, expected at least 3",
                            polygon.len()
                        ),
                    ));
                }
                for k in 1..polygon.len() - 1 {
                    mesh.triangles
                        .push([polygon[0], polygon[k], polygon[k + 1]]);
                }
            }
            _ => {}
        }
    }
    Ok(mesh)
}

/// Write `v x y z` and 1-based `f a b c` records. `f32` `Display` prints the shortest decimal
/// that parses back to the same value, so a round trip is exact.
pub(super) fn write_obj(mesh: &Mesh, mut w: impl Write) -> std::io::Result<()> {
    writeln!(
        w,
        "# icaps mesh: {} vertices, {} triangles",
        mesh.vertices.len(),
        mesh.triangles.len()
    )?;
    for v in &mesh.vertices {
        writeln!(w, "v {} {} {}", v.x, v.y, v.z)?;
    }
    for t in &mesh.triangles {
        writeln!(w, "f {} {} {}", t[0] + 1, t[1] + 1, t[2] + 1)?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::mem_path;

    fn read(text: &str) -> Result<Mesh, MeshError> {
        parse_obj(text.as_bytes(), &mem_path())
    }

    fn err(text: &str) -> String {
        read(text).unwrap_err().to_string()
    }

    #[test]
    fn all_face_forms_and_negative_indices() {
        let text = "# a quad and a triangle\r\nmtllib x.mtl\nv 0 0 0\nv 1 0 0\nv 1 1 0 1.0\n\
                    vt 0 0\nvn 0 0 1\nv 0 1 0\ng quad\nf 1/1/1 2//1 3/1 4\nusemtl m\n\
                    f -4 -2 -1 # relative\ns off\nl 1 2\n";
        let m = read(text).unwrap();
        assert_eq!(m.vertices.len(), 4);
        assert_eq!(m.vertices[2], Point3::new(1.0, 1.0, 0.0));
        assert_eq!(m.triangles, vec![[0, 1, 2], [0, 2, 3], [0, 2, 3]]);
    }

    #[test]
    fn errors_name_the_line() {
        assert!(err("v 0 0 0\nv 1 0\n").contains("line 2: vertex has 2 coordinates"));
        assert!(err("v 0 0 x\n").contains("line 1: bad vertex coordinate 'x'"));
        assert!(err("v 0 0 nan\n").contains("line 1: bad vertex coordinate 'nan'"));
        assert!(err("v 0 0 0\nf 1 2 3\n").contains("line 2: vertex index 2 out of range"));
        assert!(err("v 0 0 0\nf 1 1 0\n").contains("vertex index 0 out of range"));
        assert!(err("v 0 0 0\nf -1 -1 -2\n").contains("vertex index -2 out of range"));
        assert!(err("v 0 0 0\nf 1 1\n").contains("line 2: face has 2 vertices"));
        assert!(err("v 0 0 0\nf 1 a/2 1\n").contains("line 2: bad face vertex 'a/2'"));
        assert!(err("v 0 0 0\nf /1 1 1\n").contains("bad face vertex '/1'"));
    }
}
