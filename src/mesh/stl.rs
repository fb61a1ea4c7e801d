//! STL (stereolithography): ASCII and binary in. STL stores every triangle with its own three
//! corners; identical positions are merged here so the mesh is indexed and can be closed.

use std::collections::HashMap;
use std::path::Path;

use nalgebra::Point3;

use super::text::{lines, parse, show, tokens};
use super::{Mesh, MeshError, malformed};

/// Builds an indexed mesh from triangle soup, merging corners with identical coordinates
/// (`-0.0` and `0.0` count as equal).
struct Welder {
    mesh: Mesh,
    index: HashMap<[u32; 3], u32>,
}

impl Welder {
    fn new(expected_triangles: usize) -> Self {
        Welder {
            mesh: Mesh {
                vertices: Vec::with_capacity(expected_triangles / 2),
                triangles: Vec::with_capacity(expected_triangles),
            },
            index: HashMap::with_capacity(expected_triangles / 2),
        }
    }

    fn vertex(&mut self, p: [f32; 3]) -> u32 {
        // `+ 0.0` maps -0.0 to 0.0, so both spellings of zero share one key.
        let key = p.map(|c| (c + 0.0).to_bits());
        let next = self.mesh.vertices.len() as u32;
        *self.index.entry(key).or_insert_with(|| {
            self.mesh.vertices.push(Point3::from(p));
            next
        })
    }

    /// Add a triangle; it is dropped if two corners merged (it had no area).
    fn triangle(&mut self, corners: [[f32; 3]; 3]) {
        let [a, b, c] = corners.map(|p| self.vertex(p));
        if a != b && b != c && c != a {
            self.mesh.triangles.push([a, b, c]);
        }
    }
}

pub(super) fn parse_stl(bytes: &[u8], path: &Path) -> Result<Mesh, MeshError> {
    let count = bytes
        .get(80..84)
        .map(|b| u32::from_le_bytes([b[0], b[1], b[2], b[3]]) as usize);
    let binary_size_matches = count.is_some_and(|n| 84 + 50 * n == bytes.len());
    // Binary headers may start with "solid" too: an exact binary size, or a NUL byte near the
    // start (zero normals, attribute bytes and count bytes have them; text never does), says
    // binary.
    let looks_like_text = !bytes.iter().take(1024).any(|&b| b == 0);
    if bytes.trim_ascii_start().starts_with(b"solid") && !binary_size_matches && looks_like_text {
        parse_ascii(bytes, path)
    } else {
        parse_binary(bytes, count, path)
    }
}

fn parse_binary(bytes: &[u8], count: Option<usize>, path: &Path) -> Result<Mesh, MeshError> {
    let count = count.ok_or_else(|| {
        malformed(
            path,
            format!(
                "truncated: a binary STL starts with an 84-byte header, file has {} bytes",
                bytes.len()
            ),
        )
    })?;
    let available = (bytes.len() - 84) / 50;
    if available < count {
        return Err(malformed(
            path,
            format!("truncated: expected {count} triangles, file ends after {available}"),
        ));
    }
    let mut welder = Welder::new(count);
    for (t, rec) in bytes[84..84 + 50 * count].chunks_exact(50).enumerate() {
        // 12 bytes normal (ignored: we trust the corner order), 3 × 12 bytes corners, 2 bytes
        // attribute.
        let f = |o: usize| f32::from_le_bytes([rec[o], rec[o + 1], rec[o + 2], rec[o + 3]]);
        let corner = |k: usize| [f(12 + 12 * k), f(16 + 12 * k), f(20 + 12 * k)];
        let corners = [corner(0), corner(1), corner(2)];
        if !corners.iter().flatten().all(|c| c.is_finite()) {
            return Err(malformed(
                path,
                format!("triangle {t}: non-finite coordinate"),
            ));
        }
        welder.triangle(corners);
    }
    Ok(welder.mesh)
}

/// ASCII STL: `solid`, then `facet normal … / outer loop / vertex x y z (×3) / endloop /
/// endfacet` records, then `endsolid`; several solids may follow each other. Loops with more
/// than three vertices are fan-triangulated.
fn parse_ascii(bytes: &[u8], path: &Path) -> Result<Mesh, MeshError> {
    let mut welder = Welder::new(bytes.len() / 256);
    let mut in_solid = false;
    let mut facet_line = None;
    let mut loop_corners: Vec<[f32; 3]> = Vec::new();
    let mut in_loop = false;
    let mut facets = 0usize;
    for (line_no, line) in lines(bytes) {
        let at = |what: String| malformed(path, format!("line {line_no}: {what}"));
        let mut toks = tokens(line);
        let Some(keyword) = toks.next() else {
            continue;
        };
        match keyword {
            b"solid" if !in_solid => in_solid = true,
            b"endsolid" if in_solid && facet_line.is_none() => in_solid = false,
            b"facet" if in_solid && facet_line.is_none() => facet_line = Some(line_no),
            b"outer" if facet_line.is_some() && !in_loop => {
                if toks.next() != Some(b"loop") {
                    return Err(at("expected 'outer loop'".into()));
                }
                in_loop = true;
                loop_corners.clear();
            }
            b"vertex" if in_loop => {
                let mut p = [0.0f32; 3];
                for (k, c) in p.iter_mut().enumerate() {
                    let tok = toks
                        .next()
                        .ok_or_else(|| at(format!("vertex has {k} coordinates, expected 3")))?;
                    *c = parse::<f32>(tok)
                        .filter(|x| x.is_finite())
                        .ok_or_else(|| at(format!("bad vertex coordinate '{}'", show(tok))))?;
                }
                loop_corners.push(p);
            }
            b"endloop" if in_loop => {
                if loop_corners.len() < 3 {
                    return Err(at(format!(
                        "loop has {} vertices, expected at least 3",
                        loop_corners.len()
                    )));
                }
                for k in 1..loop_corners.len() - 1 {
                    welder.triangle([loop_corners[0], loop_corners[k], loop_corners[k + 1]]);
                }
                in_loop = false;
            }
            b"endfacet" if facet_line.is_some() && !in_loop => {
                facet_line = None;
                facets += 1;
            }
            other => {
                return Err(at(format!("unexpected '{}'", show(other))));
            }
        }
    }
    if let Some(start) = facet_line {
        return Err(malformed(
            path,
            format!("truncated: the facet that starts on line {start} is not closed"),
        ));
    }
    if in_solid {
        return Err(malformed(
            path,
            format!("truncated: no 'endsolid' (file ends after {facets} facets)"),
        ));
    }
    Ok(welder.mesh)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::mem_path;

    fn read(bytes: &[u8]) -> Result<Mesh, MeshError> {
        parse_stl(bytes, &mem_path())
    }

    fn err(bytes: &[u8]) -> String {
        read(bytes).unwrap_err().to_string()
    }

    /// A binary STL of `tris`, with a header that starts with "solid" to test the detection.
    fn binary(tris: &[[[f32; 3]; 3]]) -> Vec<u8> {
        let mut b = b"solid but binary".to_vec();
        b.resize(80, b' ');
        b.extend((tris.len() as u32).to_le_bytes());
        for t in tris {
            b.extend([0u8; 12]);
            for c in t.iter().flatten() {
                b.extend(c.to_le_bytes());
            }
            b.extend([0u8; 2]);
        }
        b
    }

    const SQUARE: [[[f32; 3]; 3]; 2] = [
        [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [1.0, 1.0, 0.0]],
        [[-0.0, 0.0, 0.0], [1.0, 1.0, 0.0], [0.0, 1.0, 0.0]],
    ];

    #[test]
    fn binary_merges_identical_corners() {
        let m = read(&binary(&SQUARE)).unwrap();
        assert_eq!(m.vertices.len(), 4);
        assert_eq!(m.triangles, vec![[0, 1, 2], [0, 2, 3]]);
        let mut b = binary(&SQUARE);
        b.truncate(b.len() - 1);
        // One byte short: no longer the exact binary size, but the NUL bytes say binary.
        let e = err(&b);
        assert!(
            e.contains("truncated: expected 2 triangles, file ends after 1"),
            "{e}"
        );
        assert!(err(b"short").contains("84-byte header, file has 5 bytes"));
        let mut nan = SQUARE;
        nan[1][2][1] = f32::NAN;
        assert!(err(&binary(&nan)).contains("triangle 1: non-finite coordinate"));
    }

    #[test]
    fn ascii_with_two_solids_and_a_quad_loop() {
        let text = "solid a b\n facet normal 0 0 1\n  outer loop\n   vertex 0 0 0\n\
                    vertex 1 0 0\n vertex 1 1 0\n vertex 0 1 0\n  endloop\n endfacet\nendsolid a\n\
                    \r\nsolid\nfacet normal 0 0 -1\nouter loop\nvertex 0 0 0\nvertex 0 1 0\n\
                    vertex -1 0 0\nendloop\nendfacet\nendsolid\n";
        let m = read(text.as_bytes()).unwrap();
        assert_eq!(m.vertices.len(), 5);
        assert_eq!(m.triangles, vec![[0, 1, 2], [0, 2, 3], [0, 3, 4]]);
    }

    #[test]
    fn ascii_errors_name_the_line() {
        let head = "solid s\nfacet normal 0 0 1\nouter loop\n";
        let e = err(format!("{head}vertex 0 0\n").as_bytes());
        assert!(e.contains("line 4: vertex has 2 coordinates"), "{e}");
        let e = err(format!("{head}vertex 0 0 q\n").as_bytes());
        assert!(e.contains("line 4: bad vertex coordinate 'q'"), "{e}");
        let e = err(format!("{head}vertex 0 0 0\nendloop\n").as_bytes());
        assert!(e.contains("line 5: loop has 1 vertices"), "{e}");
        let e = err(format!("{head}vertex 0 0 0\nvertex 1 0 0\nvertex 1 1 0\n").as_bytes());
        assert!(
            e.contains("truncated: the facet that starts on line 2"),
            "{e}"
        );
        let e = err(
            format!("{head}vertex 0 0 0\nvertex 1 0 0\nvertex 1 1 0\nendloop\nendfacet\n")
                .as_bytes(),
        );
        assert!(
            e.contains("truncated: no 'endsolid' (file ends after 1 facets)"),
            "{e}"
        );
        let e = err(b"solid s\nvertex 0 0 0\n");
        assert!(e.contains("line 2: unexpected 'vertex'"), "{e}");
    }
}
