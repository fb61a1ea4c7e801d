//! PLY (Stanford polygon format): ASCII and binary (little and big endian) in, any of the three
//! out.

use std::io::Write;
use std::path::Path;

use nalgebra::Point3;

use super::text::{Tokens, parse, show, tokens};
use super::{Mesh, MeshError, malformed};

/// The body encoding of a PLY file.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PlyFormat {
    /// `format ascii 1.0`: whitespace-separated text.
    Ascii,
    /// `format binary_little_endian 1.0`.
    BinaryLittleEndian,
    /// `format binary_big_endian 1.0`.
    BinaryBigEndian,
}

/// A PLY scalar type.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Scalar {
    I8,
    U8,
    I16,
    U16,
    I32,
    U32,
    F32,
    F64,
}

impl Scalar {
    /// The type of a header name; both the classic (`uchar`) and sized (`uint8`) spellings.
    fn from_name(name: &[u8]) -> Option<Scalar> {
        Some(match name {
            b"char" | b"int8" => Scalar::I8,
            b"uchar" | b"uint8" => Scalar::U8,
            b"short" | b"int16" => Scalar::I16,
            b"ushort" | b"uint16" => Scalar::U16,
            b"int" | b"int32" => Scalar::I32,
            b"uint" | b"uint32" => Scalar::U32,
            b"float" | b"float32" => Scalar::F32,
            b"double" | b"float64" => Scalar::F64,
            _ => return None,
        })
    }

    fn size(self) -> usize {
        match self {
            Scalar::I8 | Scalar::U8 => 1,
            Scalar::I16 | Scalar::U16 => 2,
            Scalar::I32 | Scalar::U32 | Scalar::F32 => 4,
            Scalar::F64 => 8,
        }
    }

    fn is_integer(self) -> bool {
        !matches!(self, Scalar::F32 | Scalar::F64)
    }
}

#[derive(Debug, Clone, Copy)]
enum Kind {
    Scalar(Scalar),
    List { count: Scalar, item: Scalar },
}

#[derive(Debug)]
struct Property {
    name: Vec<u8>,
    kind: Kind,
}

#[derive(Debug)]
struct Element {
    name: Vec<u8>,
    count: u64,
    props: Vec<Property>,
}

/// The parsed header and the byte offset and line number where the body starts.
struct Header {
    format: PlyFormat,
    elements: Vec<Element>,
    body_offset: usize,
    body_line: usize,
}

fn parse_header(bytes: &[u8], path: &Path) -> Result<Header, MeshError> {
    let mut format = None;
    let mut elements: Vec<Element> = Vec::new();
    let mut offset = 0;
    for (line_no, raw) in bytes
        .split(|&b| b == b'\n')
        .enumerate()
        .map(|(i, l)| (i + 1, l))
    {
        offset += raw.len() + 1;
        let line = raw.strip_suffix(b"\r").unwrap_or(raw);
        let at = |what: String| malformed(path, format!("line {line_no}: {what}"));
        if line_no == 1 {
            if line.trim_ascii_end() != b"ply" {
                return Err(malformed(
                    path,
                    format!("not a PLY file: line 1 is '{}', expected 'ply'", show(line)),
                ));
            }
            continue;
        }
        let toks: Vec<&[u8]> = tokens(line).collect();
        match toks.as_slice() {
            [] | [b"comment", ..] | [b"obj_info", ..] => {}
            [b"format", f, _version] => {
                format = Some(match *f {
                    b"ascii" => PlyFormat::Ascii,
                    b"binary_little_endian" => PlyFormat::BinaryLittleEndian,
                    b"binary_big_endian" => PlyFormat::BinaryBigEndian,
                    other => return Err(at(format!("unknown format '{}'", show(other)))),
                });
            }
            [b"element", name, count] => {
                let count = parse::<u64>(count)
                    .ok_or_else(|| at(format!("bad element count '{}'", show(count))))?;
                if elements.iter().any(|e| e.name == *name) {
                    return Err(at(format!("second element '{}'", show(name))));
                }
                elements.push(Element {
                    name: name.to_vec(),
                    count,
                    props: Vec::new(),
                });
            }
            [b"property", b"list", count, item, name] => {
                let scalar = |t: &[u8]| {
                    Scalar::from_name(t)
                        .ok_or_else(|| at(format!("unsupported property type '{}'", show(t))))
                };
                let (count_t, item_t) = (scalar(count)?, scalar(item)?);
                if !count_t.is_integer() {
                    return Err(at(format!(
                        "list count type '{}' is not an integer type",
                        show(count)
                    )));
                }
                let el = elements
                    .last_mut()
                    .ok_or_else(|| at("property before any element".into()))?;
                el.props.push(Property {
                    name: name.to_vec(),
                    kind: Kind::List {
                        count: count_t,
                        item: item_t,
                    },
                });
            }
            [b"property", t, name] => {
                let t = Scalar::from_name(t)
                    .ok_or_else(|| at(format!("unsupported property type '{}'", show(t))))?;
                let el = elements
                    .last_mut()
                    .ok_or_else(|| at("property before any element".into()))?;
                el.props.push(Property {
                    name: name.to_vec(),
                    kind: Kind::Scalar(t),
                });
            }
            [b"end_header"] => {
                let format =
                    format.ok_or_else(|| malformed(path, "header has no 'format' line"))?;
                return Ok(Header {
                    format,
                    elements,
                    body_offset: offset.min(bytes.len()),
                    body_line: line_no + 1,
                });
            }
            _ => return Err(at(format!("unexpected header line '{}'", show(line)))),
        }
    }
    Err(malformed(
        path,
        "truncated: the header has no 'end_header' line",
    ))
}

/// Why a value could not be read from the body.
enum ReadFail {
    /// The data ended.
    End,
    /// An ASCII token that is not a value of the property's type (token, line).
    Bad(String, usize),
}

/// The body of a PLY file, as a source of scalar values.
enum Body<'a> {
    Binary {
        bytes: &'a [u8],
        pos: usize,
        big_endian: bool,
    },
    Ascii(Tokens<'a>),
}

impl Body<'_> {
    /// The next value of type `t`, as f64 (every PLY integer type converts exactly).
    fn read(&mut self, t: Scalar) -> Result<f64, ReadFail> {
        match self {
            Body::Binary {
                bytes,
                pos,
                big_endian,
            } => {
                let raw = bytes.get(*pos..*pos + t.size()).ok_or(ReadFail::End)?;
                *pos += t.size();
                let mut b = [0u8; 8];
                b[..raw.len()].copy_from_slice(raw);
                if *big_endian {
                    b[..raw.len()].reverse();
                }
                // `b` now holds the little-endian bytes, zero-padded.
                Ok(match t {
                    Scalar::I8 => f64::from(b[0] as i8),
                    Scalar::U8 => f64::from(b[0]),
                    Scalar::I16 => f64::from(i16::from_le_bytes([b[0], b[1]])),
                    Scalar::U16 => f64::from(u16::from_le_bytes([b[0], b[1]])),
                    Scalar::I32 => f64::from(i32::from_le_bytes([b[0], b[1], b[2], b[3]])),
                    Scalar::U32 => f64::from(u32::from_le_bytes([b[0], b[1], b[2], b[3]])),
                    Scalar::F32 => f64::from(f32::from_le_bytes([b[0], b[1], b[2], b[3]])),
                    Scalar::F64 => f64::from_le_bytes(b),
                })
            }
            Body::Ascii(toks) => {
                let tok = toks.next().ok_or(ReadFail::End)?;
                let value = match t {
                    Scalar::I8 => parse::<i8>(tok).map(f64::from),
                    Scalar::U8 => parse::<u8>(tok).map(f64::from),
                    Scalar::I16 => parse::<i16>(tok).map(f64::from),
                    Scalar::U16 => parse::<u16>(tok).map(f64::from),
                    Scalar::I32 => parse::<i32>(tok).map(f64::from),
                    Scalar::U32 => parse::<u32>(tok).map(f64::from),
                    // Parsed as f32 directly: exact for what `write` prints.
                    Scalar::F32 => parse::<f32>(tok).map(f64::from),
                    Scalar::F64 => parse::<f64>(tok),
                };
                value.ok_or_else(|| ReadFail::Bad(show(tok), toks.line()))
            }
        }
    }
}

/// What an element is to us.
#[derive(Clone, Copy, PartialEq, Eq)]
enum Role {
    Vertex,
    Face,
    Other,
}

pub(super) fn parse_ply(bytes: &[u8], path: &Path) -> Result<Mesh, MeshError> {
    let header = parse_header(bytes, path)?;
    let body_bytes = &bytes[header.body_offset..];

    // Which properties we need: vertex x, y, z and the face index list.
    let vertex = header
        .elements
        .iter()
        .find(|e| e.name == b"vertex")
        .ok_or_else(|| malformed(path, "the header declares no 'vertex' element"))?;
    let mut xyz_slot = Vec::with_capacity(vertex.props.len());
    for p in &vertex.props {
        let slot = match p.name.as_slice() {
            b"x" => Some(0),
            b"y" => Some(1),
            b"z" => Some(2),
            _ => None,
        };
        if slot.is_some() && matches!(p.kind, Kind::List { .. }) {
            return Err(malformed(
                path,
                format!("vertex property '{}' is a list", show(&p.name)),
            ));
        }
        xyz_slot.push(slot);
    }
    for (k, axis) in ["x", "y", "z"].iter().enumerate() {
        if !xyz_slot.contains(&Some(k)) {
            return Err(malformed(
                path,
                format!("element 'vertex' has no property '{axis}'"),
            ));
        }
    }
    let n_vertices = vertex.count;
    if n_vertices > u64::from(u32::MAX) {
        return Err(malformed(
            path,
            format!("{n_vertices} vertices is more than {} supported", u32::MAX),
        ));
    }
    let mut index_prop = None;
    if let Some(face) = header.elements.iter().find(|e| e.name == b"face") {
        let k = face
            .props
            .iter()
            .position(|p| p.name == b"vertex_indices" || p.name == b"vertex_index")
            .ok_or_else(|| {
                malformed(
                    path,
                    "element 'face' has no 'vertex_indices' (or 'vertex_index') property",
                )
            })?;
        match face.props[k].kind {
            Kind::List { item, .. } if item.is_integer() => index_prop = Some(k),
            Kind::List { .. } => {
                return Err(malformed(
                    path,
                    "unsupported property type: the face index list has a non-integer item type",
                ));
            }
            Kind::Scalar(_) => {
                return Err(malformed(
                    path,
                    "face property 'vertex_indices' is not a list",
                ));
            }
        }
    }

    let mut body = match header.format {
        PlyFormat::Ascii => Body::Ascii(Tokens::new(body_bytes, header.body_line)),
        f => Body::Binary {
            bytes: body_bytes,
            pos: 0,
            big_endian: f == PlyFormat::BinaryBigEndian,
        },
    };
    let mut mesh = Mesh::default();
    let mut polygon: Vec<u32> = Vec::new();
    for el in &header.elements {
        if el.props.is_empty() {
            continue; // instances hold no data
        }
        let role = match el.name.as_slice() {
            b"vertex" => Role::Vertex,
            b"face" => Role::Face,
            _ => Role::Other,
        };
        let label = match role {
            Role::Vertex => "vertices".to_string(),
            Role::Face => "faces".to_string(),
            Role::Other => format!("'{}' elements", show(&el.name)),
        };
        // Never reserve more than the remaining bytes could hold.
        let cap = (el.count as usize).min(body_bytes.len() / (2 * el.props.len()));
        match role {
            Role::Vertex => mesh.vertices.reserve(cap),
            Role::Face => mesh.triangles.reserve(cap),
            Role::Other => {}
        }
        for i in 0..el.count {
            let fail = |f: ReadFail, prop: &[u8]| match f {
                ReadFail::End => malformed(
                    path,
                    format!(
                        "truncated: expected {} {label}, file ends after {i}",
                        el.count
                    ),
                ),
                ReadFail::Bad(tok, line) => malformed(
                    path,
                    format!(
                        "line {line}: bad value '{tok}' for property '{}' of {} {i}",
                        show(prop),
                        show(&el.name)
                    ),
                ),
            };
            let mut xyz = [0.0f64; 3];
            polygon.clear();
            for (k, p) in el.props.iter().enumerate() {
                match p.kind {
                    Kind::Scalar(t) => {
                        let v = body.read(t).map_err(|f| fail(f, &p.name))?;
                        if role == Role::Vertex
                            && let Some(slot) = xyz_slot[k]
                        {
                            xyz[slot] = v;
                        }
                    }
                    Kind::List { count, item } => {
                        let n = body.read(count).map_err(|f| fail(f, &p.name))?;
                        if n < 0.0 {
                            return Err(malformed(
                                path,
                                format!(
                                    "{} {i}: negative list length {n} for '{}'",
                                    show(&el.name),
                                    show(&p.name)
                                ),
                            ));
                        }
                        let is_index = role == Role::Face && index_prop == Some(k);
                        for _ in 0..n as u64 {
                            let v = body.read(item).map_err(|f| fail(f, &p.name))?;
                            if is_index {
                                if !(v >= 0.0 && v < n_vertices as f64) {
                                    return Err(malformed(
                                        path,
                                        format!(
                                            "face {i}: vertex index {v} out of range ({n_vertices} vertices)"
                                        ),
                                    ));
                                }
                                polygon.push(v as u32);
                            }
                        }
                    }
                }
            }
            match role {
                Role::Vertex => {
                    let p = Point3::new(xyz[0] as f32, xyz[1] as f32, xyz[2] as f32);
                    if !p.coords.iter().all(|c| c.is_finite()) {
                        return Err(malformed(
                            path,
                            format!("vertex {i}: non-finite coordinate {:?}", xyz),
                        ));
                    }
                    mesh.vertices.push(p);
                }
                Role::Face => {
                    if polygon.len() < 3 {
                        return Err(malformed(
                            path,
                            format!(
                                "face {i} has {} vertices, expected at least 3",
                                polygon.len()
                            ),
                        ));
                    }
                    for k in 1..polygon.len() - 1 {
                        mesh.triangles
                            .push([polygon[0], polygon[k], polygon[k + 1]]);
                    }
                }
                Role::Other => {}
            }
        }
    }
    Ok(mesh)
}

/// Write a PLY with `float` x, y, z and a `uchar`/`uint` `vertex_indices` list. ASCII values are
/// printed with `f32` `Display`, which reads back to the same bits.
pub(super) fn write_ply(mesh: &Mesh, mut w: impl Write, format: PlyFormat) -> std::io::Result<()> {
    let name = match format {
        PlyFormat::Ascii => "ascii",
        PlyFormat::BinaryLittleEndian => "binary_little_endian",
        PlyFormat::BinaryBigEndian => "binary_big_endian",
    };
    write!(
        w,
        "ply\nformat {name} 1.0\ncomment written by icaps\nelement vertex {}\n\
         property float x\nproperty float y\nproperty float z\nelement face {}\n\
         property list uchar uint vertex_indices\nend_header\n",
        mesh.vertices.len(),
        mesh.triangles.len()
    )?;
    let f32_bytes = |x: f32| match format {
        PlyFormat::BinaryBigEndian => x.to_be_bytes(),
        _ => x.to_le_bytes(),
    };
    let u32_bytes = |x: u32| match format {
        PlyFormat::BinaryBigEndian => x.to_be_bytes(),
        _ => x.to_le_bytes(),
    };
    match format {
        PlyFormat::Ascii => {
            for v in &mesh.vertices {
                writeln!(w, "{} {} {}", v.x, v.y, v.z)?;
            }
            for t in &mesh.triangles {
                writeln!(w, "3 {} {} {}", t[0], t[1], t[2])?;
            }
        }
        PlyFormat::BinaryLittleEndian | PlyFormat::BinaryBigEndian => {
            for v in &mesh.vertices {
                for c in [v.x, v.y, v.z] {
                    w.write_all(&f32_bytes(c))?;
                }
            }
            for t in &mesh.triangles {
                w.write_all(&[3])?;
                for &i in t {
                    w.write_all(&u32_bytes(i))?;
                }
            }
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::mem_path;
    use crate::mesh::test_shapes::cuboid;

    fn read(bytes: &[u8]) -> Result<Mesh, MeshError> {
        parse_ply(bytes, &mem_path())
    }

    fn err(bytes: &[u8]) -> String {
        read(bytes).unwrap_err().to_string()
    }

    const HEAD: &str = "ply\r\nformat ascii 1.0\r\ncomment x\r\nelement vertex 4\r\n";

    #[test]
    fn ascii_with_extra_elements_and_properties() {
        let text = format!(
            "{HEAD}property uchar red\nproperty double z\nproperty list uchar float junk\n\
             property int16 x\nproperty float32 y\nelement edge 1\nproperty int a\n\
             property list uint8 int b\nelement face 2\nproperty uchar flags\n\
             property list int uint16 vertex_index\nelement material 0\nproperty int q\n\
             end_header\n\
             255 0.5 2 1.0 2.0 1 2\n0 0 0 -1 7\n0 1.5 1 9 0 0\n\
             0 2.5 0 3 0\n\
             1 2 0 1\n\
             0 3 0 1 2\n1 4 0 1 2 3\n"
        );
        let m = read(text.as_bytes()).unwrap();
        assert_eq!(
            m.vertices,
            vec![
                Point3::new(1.0, 2.0, 0.5),
                Point3::new(-1.0, 7.0, 0.0),
                Point3::new(0.0, 0.0, 1.5),
                Point3::new(3.0, 0.0, 2.5),
            ]
        );
        assert_eq!(m.triangles, vec![[0, 1, 2], [0, 1, 2], [0, 2, 3]]);
    }

    #[test]
    fn binary_big_endian_and_mixed_types() {
        // Vertices as double, faces as uint8 count + int32 indices, big endian, with an
        // extra int16 vertex property.
        let mut b = b"ply\nformat binary_big_endian 1.0\nelement vertex 3\nproperty double x\n\
            property short s\nproperty double y\nproperty double z\nelement face 1\n\
            property list uchar int vertex_indices\nend_header\n"
            .to_vec();
        for (i, p) in [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.25f64]]
            .iter()
            .enumerate()
        {
            b.extend(p[0].to_be_bytes());
            b.extend((i as i16 - 7).to_be_bytes());
            b.extend(p[1].to_be_bytes());
            b.extend(p[2].to_be_bytes());
        }
        b.push(3);
        for i in [2i32, 1, 0] {
            b.extend(i.to_be_bytes());
        }
        let m = read(&b).unwrap();
        assert_eq!(m.vertices[2], Point3::new(0.0, 1.0, 0.25));
        assert_eq!(m.triangles, vec![[2, 1, 0]]);
        // Every prefix of the body is truncated, and says so precisely.
        let body_start = b.len() - 3 * 26 - 13;
        let e = err(&b[..body_start + 30]);
        assert!(
            e.contains("truncated: expected 3 vertices, file ends after 1"),
            "{e}"
        );
        let e = err(&b[..b.len() - 1]);
        assert!(
            e.contains("truncated: expected 1 faces, file ends after 0"),
            "{e}"
        );
    }

    #[test]
    fn round_trip_big_endian() {
        let m = cuboid(0.3, 0.2, 0.1);
        let mut out = Vec::new();
        write_ply(&m, &mut out, PlyFormat::BinaryBigEndian).unwrap();
        assert_eq!(read(&out).unwrap(), m);
    }

    #[test]
    fn header_errors_are_precise() {
        assert!(err(b"plx\n").contains("not a PLY file: line 1 is 'plx'"));
        assert!(err(b"ply\nformat foo 1.0\n").contains("line 2: unknown format 'foo'"));
        assert!(
            err(b"ply\nformat ascii 1.0\nelement vertex 1\nproperty int64 x\n")
                .contains("line 4: unsupported property type 'int64'")
        );
        assert!(
            err(b"ply\nformat ascii 1.0\nelement vertex 1\nproperty list float int x\n")
                .contains("line 4: list count type 'float' is not an integer type")
        );
        assert!(
            err(b"ply\nformat ascii 1.0\nproperty float x\n")
                .contains("line 3: property before any element")
        );
        assert!(
            err(b"ply\nformat ascii 1.0\nelement vertex -3\n")
                .contains("line 3: bad element count '-3'")
        );
        assert!(
            err(b"ply\nformat ascii 1.0\nelement vertex 1\n")
                .contains("truncated: the header has no 'end_header'")
        );
        assert!(err(b"ply\nelement vertex 0\nend_header\n").contains("no 'format' line"));
        assert!(err(b"ply\nformat ascii 1.0\nbanana\n").contains("line 3: unexpected header"));
        let no_z = "ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\n\
                    property float y\nend_header\n1 2\n";
        assert!(err(no_z.as_bytes()).contains("element 'vertex' has no property 'z'"));
        let float_idx = format!(
            "{HEAD}property float x\nproperty float y\nproperty float z\nelement face 0\n\
             property list uchar float vertex_indices\nend_header\n"
        );
        assert!(err(float_idx.as_bytes()).contains("non-integer item type"));
    }

    #[test]
    fn body_errors_are_precise() {
        let head = format!(
            "{HEAD}property float x\nproperty float y\nproperty float z\nelement face 1\n\
             property list uchar int vertex_indices\nend_header\n"
        );
        let body = "0 0 0\n1 0 0\n0 1 0\n0 0 1\n3 0 1 2\n";
        assert!(read(format!("{head}{body}").as_bytes()).is_ok());
        let e = err(format!("{head}0 0 0\n1 0 0\n0 1").as_bytes());
        assert!(
            e.contains("truncated: expected 4 vertices, file ends after 2"),
            "{e}"
        );
        let e = err(format!("{head}0 0 0\n1 0 0\n0 x 0\n").as_bytes());
        assert!(
            e.contains("line 13: bad value 'x' for property 'y' of vertex 2"),
            "{e}"
        );
        let e = err(format!("{head}0 0 0\n1 0 0\n0 1 0\n0 0 1\n3 0 1 4\n").as_bytes());
        assert!(
            e.contains("face 0: vertex index 4 out of range (4 vertices)"),
            "{e}"
        );
        let e = err(format!("{head}0 0 0\n1 0 0\n0 1 0\n0 0 1\n3 0 -1 2\n").as_bytes());
        assert!(e.contains("vertex index -1 out of range"), "{e}");
        let e = err(format!("{head}0 0 0\n1 0 0\n0 1 0\n0 0 1\n2 0 1\n").as_bytes());
        assert!(e.contains("face 0 has 2 vertices"), "{e}");
        let e = err(format!("{head}0 0 0\n1 0 0\n0 1 0\n0 0 inf\n").as_bytes());
        assert!(e.contains("vertex 3: non-finite coordinate"), "{e}");
    }
}
