//! PLY reader (ASCII, `binary_little_endian`, `binary_big_endian`).
//!
//! Vertex properties read: `x y z`, `nx ny nz`, colour `red green blue` (also `r g b`,
//! `diffuse_red ...`; 8-bit or 16-bit integers and floats 0..1, taken as sRGB and linearised),
//! texture coordinates `s t` / `u v` / `texture_u texture_v` (v flipped to glTF's v down). Faces:
//! the list property `vertex_indices` or `vertex_index`, fan-triangulated. Every other element and
//! property is parsed and skipped. A file without faces is a point set.

use super::asset::{fan, AssetGeometry, FormatError, PointAsset};
use crate::geom::mesh::Mesh;
use glam::{Vec2, Vec3};

#[derive(Debug, Clone, Copy, PartialEq)]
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
    fn parse(name: &str) -> Option<Self> {
        Some(match name {
            "char" | "int8" => Self::I8,
            "uchar" | "uint8" => Self::U8,
            "short" | "int16" => Self::I16,
            "ushort" | "uint16" => Self::U16,
            "int" | "int32" => Self::I32,
            "uint" | "uint32" => Self::U32,
            "float" | "float32" => Self::F32,
            "double" | "float64" => Self::F64,
            _ => return None,
        })
    }

    fn size(self) -> usize {
        match self {
            Self::I8 | Self::U8 => 1,
            Self::I16 | Self::U16 => 2,
            Self::I32 | Self::U32 | Self::F32 => 4,
            Self::F64 => 8,
        }
    }

    /// Full-scale value of an integer colour channel (1 for floats).
    fn colour_scale(self) -> f64 {
        match self {
            Self::U8 | Self::I8 => 255.0,
            Self::U16 | Self::I16 => 65_535.0,
            Self::U32 | Self::I32 => u32::MAX as f64,
            Self::F32 | Self::F64 => 1.0,
        }
    }
}

#[derive(Debug, Clone)]
enum PropKind {
    Scalar(Scalar),
    List { count: Scalar, item: Scalar },
}

#[derive(Debug, Clone)]
struct Property {
    name: String,
    kind: PropKind,
}

#[derive(Debug, Clone)]
struct Element {
    name: String,
    count: usize,
    properties: Vec<Property>,
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Encoding {
    Ascii,
    LittleEndian,
    BigEndian,
}

fn err(message: impl Into<String>) -> FormatError {
    FormatError::Ply(message.into())
}

/// Source of values: ASCII tokens or binary numbers.
enum Values<'a> {
    Ascii(std::str::SplitAsciiWhitespace<'a>),
    Binary { data: &'a [u8], pos: usize, big_endian: bool },
}

impl Values<'_> {
    fn next(&mut self, ty: Scalar) -> Result<f64, FormatError> {
        match self {
            Values::Ascii(tokens) => {
                let tok = tokens.next().ok_or_else(|| err("unexpected end of ASCII data"))?;
                tok.parse::<f64>().map_err(|_| err(format!("bad number {tok:?} in ASCII data")))
            }
            Values::Binary { data, pos, big_endian } => {
                let n = ty.size();
                let bytes = data.get(*pos..*pos + n).ok_or_else(|| err("unexpected end of binary data"))?;
                *pos += n;
                let mut buf = [0u8; 8];
                buf[..n].copy_from_slice(bytes);
                if *big_endian {
                    buf[..n].reverse();
                }
                Ok(match ty {
                    Scalar::I8 => buf[0] as i8 as f64,
                    Scalar::U8 => buf[0] as f64,
                    Scalar::I16 => i16::from_le_bytes([buf[0], buf[1]]) as f64,
                    Scalar::U16 => u16::from_le_bytes([buf[0], buf[1]]) as f64,
                    Scalar::I32 => i32::from_le_bytes([buf[0], buf[1], buf[2], buf[3]]) as f64,
                    Scalar::U32 => u32::from_le_bytes([buf[0], buf[1], buf[2], buf[3]]) as f64,
                    Scalar::F32 => f32::from_le_bytes([buf[0], buf[1], buf[2], buf[3]]) as f64,
                    Scalar::F64 => f64::from_le_bytes(buf),
                })
            }
        }
    }
}

fn parse_header(bytes: &[u8]) -> Result<(Encoding, Vec<Element>, usize), FormatError> {
    let end = find(bytes, b"end_header").ok_or_else(|| err("no end_header line"))?;
    let mut body = end + b"end_header".len();
    if bytes.get(body) == Some(&b'\r') {
        body += 1;
    }
    if bytes.get(body) == Some(&b'\n') {
        body += 1;
    }
    let header = std::str::from_utf8(&bytes[..end]).map_err(|_| err("header is not UTF-8 text"))?;
    let mut encoding = None;
    let mut elements: Vec<Element> = Vec::new();
    for (i, line) in header.lines().enumerate() {
        let line = line.trim();
        let t: Vec<&str> = line.split_whitespace().collect();
        match t.first().copied() {
            None | Some("comment" | "obj_info") => {}
            Some("ply") if i == 0 => {}
            Some("format") => {
                encoding = Some(match t.get(1).copied() {
                    Some("ascii") => Encoding::Ascii,
                    Some("binary_little_endian") => Encoding::LittleEndian,
                    Some("binary_big_endian") => Encoding::BigEndian,
                    other => return Err(err(format!("unknown format {other:?}"))),
                });
            }
            Some("element") => {
                let (Some(name), Some(count)) = (t.get(1), t.get(2).and_then(|c| c.parse::<usize>().ok())) else {
                    return Err(err(format!("bad element line {line:?}")));
                };
                elements.push(Element { name: (*name).to_owned(), count, properties: Vec::new() });
            }
            Some("property") => {
                let element = elements.last_mut().ok_or_else(|| err("property before any element"))?;
                let kind_name = t.get(1).copied().unwrap_or("");
                let (kind, name) = if kind_name == "list" {
                    match (t.get(2).and_then(|s| Scalar::parse(s)), t.get(3).and_then(|s| Scalar::parse(s)), t.get(4)) {
                        (Some(count), Some(item), Some(name)) => (PropKind::List { count, item }, name),
                        _ => return Err(err(format!("bad list property {line:?}"))),
                    }
                } else {
                    match (Scalar::parse(kind_name), t.get(2)) {
                        (Some(s), Some(name)) => (PropKind::Scalar(s), name),
                        _ => return Err(err(format!("bad property {line:?}"))),
                    }
                };
                element.properties.push(Property { name: (*name).to_owned(), kind });
            }
            Some(other) => return Err(err(format!("unknown header keyword {other:?}"))),
        }
    }
    let encoding = encoding.ok_or_else(|| err("no format line"))?;
    Ok((encoding, elements, body))
}

fn find(haystack: &[u8], needle: &[u8]) -> Option<usize> {
    haystack.windows(needle.len()).position(|w| w == needle)
}

/// Which vertex property feeds which output slot.
#[derive(Default)]
struct VertexSlots {
    pos: [Option<usize>; 3],
    normal: [Option<usize>; 3],
    color: [Option<usize>; 3],
    uv: [Option<usize>; 2],
}

impl VertexSlots {
    fn new(props: &[Property]) -> Self {
        let find = |names: &[&str]| {
            props.iter().position(|p| names.contains(&p.name.as_str()) && matches!(p.kind, PropKind::Scalar(_)))
        };
        Self {
            pos: [find(&["x"]), find(&["y"]), find(&["z"])],
            normal: [find(&["nx"]), find(&["ny"]), find(&["nz"])],
            color: [
                find(&["red", "r", "diffuse_red"]),
                find(&["green", "g", "diffuse_green"]),
                find(&["blue", "b", "diffuse_blue"]),
            ],
            uv: [find(&["s", "u", "texture_u"]), find(&["t", "v", "texture_v"])],
        }
    }
}

fn all<const N: usize>(slots: [Option<usize>; N]) -> Option<[usize; N]> {
    let mut out = [0; N];
    for (o, s) in out.iter_mut().zip(slots) {
        *o = s?;
    }
    Some(out)
}

fn srgb_f_to_linear(c: f64) -> f32 {
    let c = c.clamp(0.0, 1.0) as f32;
    if c <= 0.04045 {
        c / 12.92
    } else {
        ((c + 0.055) / 1.055).powf(2.4)
    }
}

/// Parses a PLY file; see the module docs.
///
/// # Errors
/// [`FormatError::Ply`] for a malformed header, truncated data, a vertex element without `x y z`.
pub fn parse_ply(bytes: &[u8]) -> Result<AssetGeometry, FormatError> {
    let (encoding, elements, body) = parse_header(bytes)?;
    let data = &bytes[body..];
    let mut values = match encoding {
        Encoding::Ascii => Values::Ascii(
            std::str::from_utf8(data).map_err(|_| err("ASCII body is not text"))?.split_ascii_whitespace(),
        ),
        Encoding::LittleEndian => Values::Binary { data, pos: 0, big_endian: false },
        Encoding::BigEndian => Values::Binary { data, pos: 0, big_endian: true },
    };
    let mut positions = Vec::new();
    let mut normals = Vec::new();
    let mut colors = Vec::new();
    let mut uvs = Vec::new();
    let mut indices = Vec::new();
    let mut saw_vertex = false;
    let mut row = Vec::new();
    let mut poly = Vec::new();
    for element in &elements {
        // Every row takes at least one byte (binary) or two (ASCII): bounds the allocation.
        let capacity = element.count.min(data.len());
        let is_vertex = element.name == "vertex";
        let is_face = element.name == "face";
        let slots = VertexSlots::new(&element.properties);
        let face_list = element.properties.iter().position(|p| {
            matches!(p.kind, PropKind::List { .. }) && (p.name == "vertex_indices" || p.name == "vertex_index")
        });
        if is_vertex {
            if saw_vertex {
                return Err(err("more than one vertex element"));
            }
            saw_vertex = true;
            positions.reserve(capacity);
        }
        let pos = if is_vertex { all(slots.pos) } else { None };
        if is_vertex && pos.is_none() {
            return Err(err("vertex element has no x, y, z properties"));
        }
        let normal = all(slots.normal).filter(|_| is_vertex);
        let color = all(slots.color).filter(|_| is_vertex);
        let uv = all(slots.uv).filter(|_| is_vertex);
        let color_scale = color.map(|c| match element.properties[c[0]].kind {
            PropKind::Scalar(s) => s.colour_scale(),
            PropKind::List { .. } => 1.0,
        });
        for _ in 0..element.count {
            row.clear();
            for (pi, prop) in element.properties.iter().enumerate() {
                match prop.kind {
                    PropKind::Scalar(s) => row.push(values.next(s)?),
                    PropKind::List { count, item } => {
                        let n = values.next(count)?;
                        if !(0.0..=1e6).contains(&n) || n.fract() != 0.0 {
                            return Err(err(format!("bad list length {n} in element {:?}", element.name)));
                        }
                        let take = Some(pi) == face_list && is_face;
                        poly.clear();
                        for _ in 0..n as usize {
                            let v = values.next(item)?;
                            if take {
                                if !(0.0..u32::MAX as f64).contains(&v) || v.fract() != 0.0 {
                                    return Err(err(format!("bad vertex index {v}")));
                                }
                                poly.push(v as u32);
                            }
                        }
                        if take {
                            if poly.len() < 3 {
                                return Err(err(format!("face with {} vertices", poly.len())));
                            }
                            fan(&poly, &mut indices);
                        }
                        row.push(n);
                    }
                }
            }
            if let Some([x, y, z]) = pos {
                positions.push(Vec3::new(row[x] as f32, row[y] as f32, row[z] as f32));
            }
            if let Some([x, y, z]) = normal {
                normals.push(Vec3::new(row[x] as f32, row[y] as f32, row[z] as f32).normalize_or(Vec3::Z));
            }
            if let (Some([r, g, b]), Some(scale)) = (color, color_scale) {
                colors.push([
                    srgb_f_to_linear(row[r] / scale),
                    srgb_f_to_linear(row[g] / scale),
                    srgb_f_to_linear(row[b] / scale),
                ]);
            }
            if let Some([u, v]) = uv {
                uvs.push(Vec2::new(row[u] as f32, 1.0 - row[v] as f32));
            }
        }
    }
    if let Values::Ascii(mut rest) = values {
        if let Some(extra) = rest.next() {
            return Err(err(format!("unexpected data {extra:?} after the last element")));
        }
    }
    if positions.is_empty() {
        return Err(FormatError::NoGeometry("PLY"));
    }
    if indices.is_empty() {
        return Ok(AssetGeometry::Points(PointAsset { positions, normals, colors }));
    }
    Ok(AssetGeometry::Meshes(vec![Mesh { positions, normals, uvs, colors, indices, ..Default::default() }]))
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::*;

    const HEADER: &str = "ply\nformat {F} 1.0\ncomment test\nelement vertex 4\nproperty float x\nproperty float y\n\
        property float z\nproperty uchar red\nproperty uchar green\nproperty uchar blue\nelement face 1\n\
        property list uchar int vertex_indices\nelement extra 1\nproperty list uchar float junk\nproperty short s\nend_header\n";

    fn check(g: AssetGeometry) {
        let AssetGeometry::Meshes(m) = g else { panic!("expected a mesh") };
        let m = &m[0];
        assert_eq!(m.positions.len(), 4);
        assert_eq!(m.indices, vec![0, 1, 2, 0, 2, 3]);
        assert_eq!(m.positions[2], Vec3::new(1.0, 1.0, -2.5));
        assert_eq!(m.colors[1], [1.0, 0.0, 0.0]);
        assert!((m.colors[3][1] - 0.2158605).abs() < 1e-5, "sRGB 128 -> linear");
    }

    #[test]
    fn ascii_and_binary_agree() {
        let verts: [([f32; 3], [u8; 3]); 4] = [
            ([0.0, 0.0, 0.0], [0, 0, 0]),
            ([1.0, 0.0, 0.0], [255, 0, 0]),
            ([1.0, 1.0, -2.5], [0, 255, 0]),
            ([0.0, 1.0, 0.0], [0, 128, 0]),
        ];
        let mut ascii = HEADER.replace("{F}", "ascii");
        for (p, c) in verts {
            ascii += &format!("{} {} {} {} {} {}\n", p[0], p[1], p[2], c[0], c[1], c[2]);
        }
        ascii += "4 0 1 2 3\n2 0.5 1.5 7\n";
        check(parse_ply(ascii.as_bytes()).unwrap());

        for (name, big) in [("binary_little_endian", false), ("binary_big_endian", true)] {
            let mut bin = HEADER.replace("{F}", name).into_bytes();
            let f = |v: f32| if big { v.to_be_bytes() } else { v.to_le_bytes() };
            for (p, c) in verts {
                for v in p {
                    bin.extend_from_slice(&f(v));
                }
                bin.extend_from_slice(&c);
            }
            bin.push(4);
            for i in 0..4i32 {
                bin.extend_from_slice(&if big { i.to_be_bytes() } else { i.to_le_bytes() });
            }
            bin.push(1);
            bin.extend_from_slice(&f(3.0));
            bin.extend_from_slice(&if big { 7i16.to_be_bytes() } else { 7i16.to_le_bytes() });
            check(parse_ply(&bin).unwrap());
            // Truncated binary data is an error, not a panic.
            assert!(parse_ply(&bin[..bin.len() - 3]).is_err());
        }
    }

    #[test]
    fn faceless_ply_is_points() {
        let ply = "ply\nformat ascii 1.0\nelement vertex 2\nproperty double x\nproperty double y\nproperty double z\n\
                   property float nx\nproperty float ny\nproperty float nz\nend_header\n1 2 3 0 0 2\n4 5 6 1 0 0\n";
        let AssetGeometry::Points(p) = parse_ply(ply.as_bytes()).unwrap() else { panic!("expected points") };
        assert_eq!(p.positions[1], Vec3::new(4.0, 5.0, 6.0));
        assert_eq!(p.normals[0], Vec3::Z);
    }

    #[test]
    fn malformed_headers_are_errors() {
        assert!(parse_ply(b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nend_header\n1\n").is_err());
        assert!(parse_ply(b"ply\nformat foo 1.0\nend_header\n").is_err());
        assert!(parse_ply(b"ply\nformat ascii 1.0\nelement vertex 1\n").is_err());
        assert!(parse_ply(b"ply\nformat ascii 1.0\nelement vertex 9999999999\nproperty float x\nproperty float y\nproperty float z\nend_header\n1 2 3\n").is_err());
    }
}
