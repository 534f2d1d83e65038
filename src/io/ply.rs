//! PLY reader (ascii, binary little and big endian; every scalar type; any list count and
//! index types; unknown elements and properties skipped) and a binary writer for meshes and
//! ElasticFusion surfel maps.
//!
//! A vertex element with a `radius` property and no faces is an ElasticFusion surfel map
//! (its normals face the camera that saw them: ElasticFusion negates its internal normals
//! before writing). Vertices with faces are a mesh; anything else is a point cloud.
//! Polygons with more than three corners are split into a fan of triangles.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use glam::Vec3;

use crate::geometry::normals;
use crate::model::reconstruction::NormalSource;
use crate::model::{Location, Problem, Reconstruction, ReconstructionKind};

/// A PLY file could not be read.
#[derive(Debug, thiserror::Error)]
pub enum PlyError {
    /// The OS failed to read the file.
    #[error(transparent)]
    File(#[from] crate::io::FileError),
    /// The header is malformed.
    #[error("{}: header line {line}: {message}", path.display())]
    Header {
        /// The file.
        path: PathBuf,
        /// 1-based header line.
        line: usize,
        /// What is wrong.
        message: String,
    },
    /// The body does not match the header.
    #[error("{}: {location}: {message}", path.display())]
    Data {
        /// The file.
        path: PathBuf,
        /// Byte offset (binary) or line (ascii).
        location: Location,
        /// What is wrong.
        message: String,
    },
    /// The file is well formed but holds no usable geometry.
    #[error("{}: {message}", path.display())]
    Content {
        /// The file.
        path: PathBuf,
        /// What is missing.
        message: String,
    },
}

/// How the body is encoded.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PlyFormat {
    /// Whitespace-separated text.
    Ascii,
    /// Binary, little endian.
    BinaryLittleEndian,
    /// Binary, big endian.
    BinaryBigEndian,
}

/// A PLY scalar type.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ScalarType {
    /// `char` / `int8`
    I8,
    /// `uchar` / `uint8`
    U8,
    /// `short` / `int16`
    I16,
    /// `ushort` / `uint16`
    U16,
    /// `int` / `int32`
    I32,
    /// `uint` / `uint32`
    U32,
    /// `float` / `float32`
    F32,
    /// `double` / `float64`
    F64,
}

impl ScalarType {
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

    /// Bytes in binary encodings.
    #[must_use]
    pub fn size(self) -> usize {
        match self {
            Self::I8 | Self::U8 => 1,
            Self::I16 | Self::U16 => 2,
            Self::I32 | Self::U32 | Self::F32 => 4,
            Self::F64 => 8,
        }
    }

    fn is_integer(self) -> bool {
        !matches!(self, Self::F32 | Self::F64)
    }
}

/// A property of an element.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum PropertyType {
    /// One value.
    Scalar(ScalarType),
    /// A count, then that many items.
    List {
        /// Type of the count.
        count: ScalarType,
        /// Type of each item.
        item: ScalarType,
    },
}

/// A named property.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Property {
    /// Its name (`x`, `red`, `vertex_indices`, …).
    pub name: String,
    /// Its type.
    pub kind: PropertyType,
}

/// An element declaration.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Element {
    /// Its name (`vertex`, `face`, …).
    pub name: String,
    /// How many records the header promises.
    pub count: u64,
    /// The properties of each record, in order.
    pub properties: Vec<Property>,
}

impl Element {
    /// The fewest bytes one record can take in a binary body (lists counted as empty).
    fn min_binary_record_bytes(&self) -> usize {
        self.properties
            .iter()
            .map(|p| match p.kind {
                PropertyType::Scalar(t) => t.size(),
                PropertyType::List { count, .. } => count.size(),
            })
            .sum()
    }

    fn property(&self, names: &[&str]) -> Option<usize> {
        names
            .iter()
            .find_map(|name| self.properties.iter().position(|p| p.name == *name))
    }
}

/// A parsed header.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct PlyHeader {
    /// Body encoding.
    pub format: PlyFormat,
    /// Elements in body order.
    pub elements: Vec<Element>,
    /// Bytes up to and including the `end_header` line.
    pub header_bytes: usize,
}

impl PlyHeader {
    /// The element named `name`.
    #[must_use]
    pub fn element(&self, name: &str) -> Option<&Element> {
        self.elements.iter().find(|e| e.name == name)
    }

    /// What kind of reconstruction the header describes, without reading the body.
    #[must_use]
    pub fn kind(&self) -> ReconstructionKind {
        let faces = self.element("face").map_or(0, |e| e.count);
        let has_radius = self
            .element("vertex")
            .is_some_and(|v| v.property(&["radius"]).is_some());
        if faces > 0 {
            ReconstructionKind::Mesh
        } else if has_radius {
            ReconstructionKind::Surfels
        } else {
            ReconstructionKind::PointCloud
        }
    }
}

/// Parses the header at the start of `bytes`.
pub fn parse_header(path: &Path, bytes: &[u8]) -> Result<PlyHeader, PlyError> {
    let header_error = |line: usize, message: String| PlyError::Header {
        path: path.to_owned(),
        line,
        message,
    };
    let mut offset = 0usize;
    let mut line_number = 0usize;
    let mut format = None;
    let mut elements: Vec<Element> = Vec::new();
    loop {
        line_number += 1;
        let Some(end) = bytes[offset..].iter().position(|&b| b == b'\n') else {
            return Err(header_error(
                line_number,
                "file ends before `end_header`".to_owned(),
            ));
        };
        let raw_line = &bytes[offset..offset + end];
        offset += end + 1;
        let line = std::str::from_utf8(raw_line)
            .map_err(|_| header_error(line_number, "header line is not text".to_owned()))?
            .trim_end_matches('\r');
        let words: Vec<&str> = line.split_ascii_whitespace().collect();
        if line_number == 1 {
            if words != ["ply"] {
                return Err(header_error(
                    1,
                    format!("expected `ply`, found {line:?}: not a PLY file"),
                ));
            }
            continue;
        }
        match words.as_slice() {
            [] | ["comment" | "obj_info", ..] => {}
            ["format", name, version] => {
                if *version != "1.0" {
                    return Err(header_error(
                        line_number,
                        format!("unsupported version {version}"),
                    ));
                }
                format = Some(match *name {
                    "ascii" => PlyFormat::Ascii,
                    "binary_little_endian" => PlyFormat::BinaryLittleEndian,
                    "binary_big_endian" => PlyFormat::BinaryBigEndian,
                    other => {
                        return Err(header_error(
                            line_number,
                            format!("unknown format {other:?}"),
                        ));
                    }
                });
            }
            ["element", name, count] => {
                let count = count.parse::<u64>().map_err(|_| {
                    header_error(
                        line_number,
                        format!("element count {count:?} is not a whole number"),
                    )
                })?;
                elements.push(Element {
                    name: (*name).to_owned(),
                    count,
                    properties: Vec::new(),
                });
            }
            ["property", "list", count, item, name] => {
                let element = elements.last_mut().ok_or_else(|| {
                    header_error(line_number, "property before any element".to_owned())
                })?;
                let parse = |t: &str| {
                    ScalarType::parse(t)
                        .ok_or_else(|| header_error(line_number, format!("unknown type {t:?}")))
                };
                let count = parse(count)?;
                if !count.is_integer() {
                    return Err(header_error(
                        line_number,
                        "list count type must be an integer".to_owned(),
                    ));
                }
                element.properties.push(Property {
                    name: (*name).to_owned(),
                    kind: PropertyType::List {
                        count,
                        item: parse(item)?,
                    },
                });
            }
            ["property", kind, name] => {
                let element = elements.last_mut().ok_or_else(|| {
                    header_error(line_number, "property before any element".to_owned())
                })?;
                let kind = ScalarType::parse(kind)
                    .ok_or_else(|| header_error(line_number, format!("unknown type {kind:?}")))?;
                element.properties.push(Property {
                    name: (*name).to_owned(),
                    kind: PropertyType::Scalar(kind),
                });
            }
            ["end_header"] => break,
            _ => return Err(header_error(line_number, format!("cannot read {line:?}"))),
        }
    }
    let format = format.ok_or_else(|| header_error(line_number, "no `format` line".to_owned()))?;
    Ok(PlyHeader {
        format,
        elements,
        header_bytes: offset,
    })
}

/// Sequential access to body values, binary or text.
trait ValueSource {
    fn scalar(&mut self, kind: ScalarType) -> Result<f64, ValueProblem>;
    fn location(&self) -> Location;
    fn remaining_bytes(&self) -> usize;
}

struct BinarySource<'a> {
    bytes: &'a [u8],
    position: usize,
    base_offset: usize,
    big_endian: bool,
}

/// Why the body holds no value where the header promises one.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
enum ValueProblem {
    /// A binary body ends early.
    #[error("file ends here ({file_bytes} bytes in all), but the header promises more data")]
    EndOfBinaryData {
        /// The file's size.
        file_bytes: usize,
    },
    /// An ascii body ends early.
    #[error("file ends here, but the header promises more values")]
    EndOfText,
    /// An ascii token is not a number.
    #[error("{0:?} is not a number")]
    NotANumber(String),
    /// An integer property holds a fraction.
    #[error("{0:?} is not a whole number")]
    NotAWholeNumber(String),
}

impl ValueSource for BinarySource<'_> {
    fn scalar(&mut self, kind: ScalarType) -> Result<f64, ValueProblem> {
        let size = kind.size();
        let Some(raw) = self.bytes.get(self.position..self.position + size) else {
            return Err(ValueProblem::EndOfBinaryData {
                file_bytes: self.base_offset + self.bytes.len(),
            });
        };
        self.position += size;
        let mut buffer = [0u8; 8];
        buffer[..size].copy_from_slice(raw);
        if self.big_endian {
            buffer[..size].reverse();
        }
        Ok(match kind {
            ScalarType::I8 => f64::from(buffer[0] as i8),
            ScalarType::U8 => f64::from(buffer[0]),
            ScalarType::I16 => f64::from(i16::from_le_bytes([buffer[0], buffer[1]])),
            ScalarType::U16 => f64::from(u16::from_le_bytes([buffer[0], buffer[1]])),
            ScalarType::I32 => f64::from(i32::from_le_bytes([
                buffer[0], buffer[1], buffer[2], buffer[3],
            ])),
            ScalarType::U32 => f64::from(u32::from_le_bytes([
                buffer[0], buffer[1], buffer[2], buffer[3],
            ])),
            ScalarType::F32 => f64::from(f32::from_le_bytes([
                buffer[0], buffer[1], buffer[2], buffer[3],
            ])),
            ScalarType::F64 => f64::from_le_bytes(buffer),
        })
    }

    fn location(&self) -> Location {
        Location::ByteOffset((self.base_offset + self.position) as u64)
    }

    fn remaining_bytes(&self) -> usize {
        self.bytes.len() - self.position
    }
}

struct AsciiSource<'a> {
    text: &'a [u8],
    position: usize,
    line: usize,
}

impl ValueSource for AsciiSource<'_> {
    fn scalar(&mut self, kind: ScalarType) -> Result<f64, ValueProblem> {
        while let Some(&b) = self.text.get(self.position) {
            if b == b'\n' {
                self.line += 1;
            }
            if !b.is_ascii_whitespace() {
                break;
            }
            self.position += 1;
        }
        let start = self.position;
        while self
            .text
            .get(self.position)
            .is_some_and(|b| !b.is_ascii_whitespace())
        {
            self.position += 1;
        }
        if start == self.position {
            return Err(ValueProblem::EndOfText);
        }
        let token = std::str::from_utf8(&self.text[start..self.position]).unwrap_or("");
        let value: f64 = token
            .parse()
            .map_err(|_| ValueProblem::NotANumber(token.to_owned()))?;
        if kind.is_integer() && value.fract() != 0.0 {
            return Err(ValueProblem::NotAWholeNumber(token.to_owned()));
        }
        Ok(value)
    }

    fn location(&self) -> Location {
        Location::Line(self.line)
    }

    fn remaining_bytes(&self) -> usize {
        self.text.len() - self.position
    }
}

/// Reads a PLY reconstruction from a file.
pub fn read_ply(path: &Path) -> Result<(Reconstruction, Vec<Problem>), PlyError> {
    let bytes = crate::io::read_file(path)?;
    parse_ply(path, &bytes)
}

/// Which vertex properties feed which field.
struct VertexLayout {
    position: [usize; 3],
    normal: Option<[usize; 3]>,
    color: Option<([usize; 3], ScalarType)>,
    radius: Option<usize>,
}

impl VertexLayout {
    fn of(path: &Path, element: &Element) -> Result<Self, PlyError> {
        let scalar = |names: &[&str]| {
            element
                .property(names)
                .filter(|&i| matches!(element.properties[i].kind, PropertyType::Scalar(_)))
        };
        let triple =
            |a: &[&str], b: &[&str], c: &[&str]| Some([scalar(a)?, scalar(b)?, scalar(c)?]);
        let position = triple(&["x"], &["y"], &["z"]).ok_or_else(|| PlyError::Content {
            path: path.to_owned(),
            message: "the vertex element has no x, y, z properties".to_owned(),
        })?;
        let normal = triple(
            &["nx", "normal_x"],
            &["ny", "normal_y"],
            &["nz", "normal_z"],
        );
        let color = triple(
            &["red", "r", "diffuse_red"],
            &["green", "g", "diffuse_green"],
            &["blue", "b", "diffuse_blue"],
        )
        .map(|indices| {
            let PropertyType::Scalar(kind) = element.properties[indices[0]].kind else {
                unreachable!("filtered to scalars above")
            };
            (indices, kind)
        });
        Ok(Self {
            position,
            normal,
            color,
            radius: scalar(&["radius"]),
        })
    }
}

fn color_byte(value: f64, kind: ScalarType) -> u8 {
    let scaled = match kind {
        ScalarType::F32 | ScalarType::F64 => value * 255.0,
        ScalarType::U16 | ScalarType::I16 => value / 257.0,
        _ => value,
    };
    scaled.round().clamp(0.0, 255.0) as u8
}

/// Parses PLY bytes into a reconstruction; warnings (skipped degenerate faces, computed
/// normals) are returned beside it.
pub fn parse_ply(path: &Path, bytes: &[u8]) -> Result<(Reconstruction, Vec<Problem>), PlyError> {
    let header = parse_header(path, bytes)?;
    let body = &bytes[header.header_bytes..];
    match header.format {
        PlyFormat::Ascii => parse_body(
            path,
            &header,
            &mut AsciiSource {
                text: body,
                position: 0,
                line: header_lines(&bytes[..header.header_bytes]) + 1,
            },
        ),
        PlyFormat::BinaryLittleEndian | PlyFormat::BinaryBigEndian => parse_body(
            path,
            &header,
            &mut BinarySource {
                bytes: body,
                position: 0,
                base_offset: header.header_bytes,
                big_endian: header.format == PlyFormat::BinaryBigEndian,
            },
        ),
    }
}

fn header_lines(header: &[u8]) -> usize {
    header.split(|&b| b == b'\n').count() - 1
}

#[expect(
    clippy::too_many_lines,
    reason = "the body parser follows the header's elements in order; split, it would hide the format's structure"
)]
fn parse_body(
    path: &Path,
    header: &PlyHeader,
    source: &mut dyn ValueSource,
) -> Result<(Reconstruction, Vec<Problem>), PlyError> {
    let data_error = |source: &dyn ValueSource, message: String| PlyError::Data {
        path: path.to_owned(),
        location: source.location(),
        message,
    };
    let vertex_element = header.element("vertex").ok_or_else(|| PlyError::Content {
        path: path.to_owned(),
        message: "no vertex element".to_owned(),
    })?;
    let layout = VertexLayout::of(path, vertex_element)?;
    let vertex_count = vertex_element.count;
    let mut positions_m = Vec::new();
    let mut normals = Vec::new();
    let mut colors = Vec::new();
    let mut radii = Vec::new();
    let mut triangles: Vec<[u32; 3]> = Vec::new();
    let mut degenerate_faces = 0usize;
    let mut values = Vec::new();
    let mut polygon: Vec<u32> = Vec::new();

    for element in &header.elements {
        // A lying count must not turn into a huge allocation: check it against what the
        // file can hold before reading.
        let min_record = if matches!(header.format, PlyFormat::Ascii) {
            element.properties.len().max(1)
        } else {
            element.min_binary_record_bytes().max(1)
        };
        let capacity = element
            .count
            .min((source.remaining_bytes() / min_record) as u64 + 1);
        if element.count > capacity {
            return Err(data_error(
                source,
                format!(
                    "the header promises {} {} records (at least {} bytes), but only {} bytes follow",
                    element.count,
                    element.name,
                    element.count.saturating_mul(min_record as u64),
                    source.remaining_bytes()
                ),
            ));
        }
        let is_vertex = std::ptr::eq(element, vertex_element);
        let is_face = element.name == "face";
        let face_list = if is_face {
            element
                .property(&["vertex_indices", "vertex_index"])
                .or_else(|| {
                    element
                        .properties
                        .iter()
                        .position(|p| matches!(p.kind, PropertyType::List { .. }))
                })
        } else {
            None
        };
        if is_vertex {
            positions_m.reserve(capacity as usize);
        }
        for record in 0..element.count {
            values.clear();
            for (property_index, property) in element.properties.iter().enumerate() {
                match property.kind {
                    PropertyType::Scalar(kind) => {
                        let value = source
                            .scalar(kind)
                            .map_err(|p| data_error(source, p.to_string()))?;
                        values.push(value);
                    }
                    PropertyType::List { count, item } => {
                        let n = source
                            .scalar(count)
                            .map_err(|p| data_error(source, p.to_string()))?;
                        if n < 0.0 || n.fract() != 0.0 {
                            return Err(data_error(
                                source,
                                format!("{} {record}: list length {n} is invalid", element.name),
                            ));
                        }
                        let n = n as usize;
                        if n.saturating_mul(item.size().min(2)) > source.remaining_bytes() {
                            return Err(data_error(
                                source,
                                format!(
                                    "{} {record}: list of {n} items runs past the end of the file",
                                    element.name
                                ),
                            ));
                        }
                        let keep = Some(property_index) == face_list;
                        if keep {
                            polygon.clear();
                        }
                        for _ in 0..n {
                            let index = source
                                .scalar(item)
                                .map_err(|p| data_error(source, p.to_string()))?;
                            if keep {
                                if index < 0.0
                                    || index >= vertex_count as f64
                                    || index.fract() != 0.0
                                {
                                    return Err(data_error(
                                        source,
                                        format!(
                                            "face {record} refers to vertex {index}, but the file has {vertex_count} vertices"
                                        ),
                                    ));
                                }
                                polygon.push(index as u32);
                            }
                        }
                        if keep {
                            if polygon.len() < 3 {
                                degenerate_faces += 1;
                            }
                            for k in 1..polygon.len().saturating_sub(1) {
                                triangles.push([polygon[0], polygon[k], polygon[k + 1]]);
                            }
                        }
                        values.push(f64::NAN);
                    }
                }
            }
            if is_vertex {
                let p = layout.position.map(|i| values[i]);
                // Finite in f64 but beyond f32 (1e39) would become infinite.
                if p.iter()
                    .any(|v| !(v.is_finite() && v.abs() <= f64::from(f32::MAX)))
                {
                    return Err(data_error(
                        source,
                        format!("vertex {record} has non-finite coordinates {p:?}"),
                    ));
                }
                positions_m.push(Vec3::new(p[0] as f32, p[1] as f32, p[2] as f32));
                if let Some(n) = layout.normal {
                    let n = n.map(|i| values[i] as f32);
                    normals.push(Vec3::from_array(n).normalize_or_zero());
                }
                if let Some((c, kind)) = layout.color {
                    colors.push(c.map(|i| color_byte(values[i], kind)));
                }
                if let Some(r) = layout.radius {
                    radii.push(values[r] as f32);
                }
            }
        }
    }

    let mut problems = Vec::new();
    if positions_m.is_empty() {
        return Err(PlyError::Content {
            path: path.to_owned(),
            message: "empty reconstruction: 0 vertices".to_owned(),
        });
    }
    if degenerate_faces > 0 {
        problems.push(Problem::warning(
            Some(path.to_owned()),
            None,
            format!("{degenerate_faces} faces with fewer than 3 vertices skipped"),
        ));
    }
    let kind = if !triangles.is_empty() {
        ReconstructionKind::Mesh
    } else if layout.radius.is_some() {
        ReconstructionKind::Surfels
    } else {
        ReconstructionKind::PointCloud
    };
    if kind != ReconstructionKind::Mesh && header.element("face").is_some_and(|f| f.count > 0) {
        problems.push(Problem::warning(
            Some(path.to_owned()),
            None,
            "all faces are degenerate: read as a point cloud",
        ));
    }
    if kind == ReconstructionKind::Surfels && radii.iter().any(|r| !(r.is_finite() && *r > 0.0)) {
        problems.push(Problem::warning(
            Some(path.to_owned()),
            None,
            "some surfels have a radius that is not positive",
        ));
    }
    let normal_source = if layout.normal.is_some() {
        NormalSource::File
    } else {
        match kind {
            ReconstructionKind::Mesh => {
                normals = normals::vertex_normals_from_faces(&positions_m, &triangles);
                NormalSource::ComputedFromFaces
            }
            ReconstructionKind::Surfels | ReconstructionKind::PointCloud => {
                normals = normals::point_normals_from_neighbours(&positions_m, Vec3::ZERO);
                NormalSource::ComputedFromNeighbours
            }
        }
    };
    Ok((
        Reconstruction {
            kind,
            positions_m,
            normals,
            normal_source,
            colors_rgb: layout.color.map(|_| colors),
            radii_m: (kind == ReconstructionKind::Surfels).then_some(radii),
            triangles,
        },
        problems,
    ))
}

/// Serialises a reconstruction as binary little-endian PLY. Surfel maps are written byte
/// for byte in ElasticFusion's layout (31-byte records: position, colour, normal, radius);
/// meshes as float positions and normals, uchar colours when present, and `uchar uint`
/// face lists; point clouds like meshes without faces.
#[must_use]
pub fn to_binary_ply(reconstruction: &Reconstruction) -> Vec<u8> {
    let count = reconstruction.positions_m.len();
    let colors = reconstruction.colors_rgb.as_deref();
    let mut header = String::from("ply\nformat binary_little_endian 1.0\n");
    let mut body = Vec::new();
    if reconstruction.kind == ReconstructionKind::Surfels {
        let _ = write!(
            header,
            "element vertex {count}\nproperty float x\nproperty float y\nproperty float z\n\
             property uchar red\nproperty uchar green\nproperty uchar blue\n\
             property float nx\nproperty float ny\nproperty float nz\nproperty float radius\nend_header\n"
        );
        for i in 0..count {
            for v in reconstruction.positions_m[i].to_array() {
                body.extend_from_slice(&v.to_le_bytes());
            }
            body.extend_from_slice(&colors.map_or([0; 3], |c| c[i]));
            for v in reconstruction.normals[i].to_array() {
                body.extend_from_slice(&v.to_le_bytes());
            }
            let radius = reconstruction.radii_m.as_ref().map_or(0.0, |r| r[i]);
            body.extend_from_slice(&radius.to_le_bytes());
        }
    } else {
        let _ = write!(
            header,
            "element vertex {count}\nproperty float x\nproperty float y\nproperty float z\n\
             property float nx\nproperty float ny\nproperty float nz\n"
        );
        if colors.is_some() {
            header.push_str("property uchar red\nproperty uchar green\nproperty uchar blue\n");
        }
        let _ = write!(
            header,
            "element face {}\nproperty list uchar uint vertex_indices\nend_header\n",
            reconstruction.triangles.len()
        );
        for i in 0..count {
            for v in reconstruction.positions_m[i]
                .to_array()
                .into_iter()
                .chain(reconstruction.normals[i].to_array())
            {
                body.extend_from_slice(&v.to_le_bytes());
            }
            if let Some(c) = colors {
                body.extend_from_slice(&c[i]);
            }
        }
        for triangle in &reconstruction.triangles {
            body.push(3);
            for index in triangle {
                body.extend_from_slice(&index.to_le_bytes());
            }
        }
    }
    let mut bytes = header.into_bytes();
    bytes.extend_from_slice(&body);
    bytes
}

/// Writes [`to_binary_ply`] atomically.
pub fn write_binary_ply(
    path: &Path,
    reconstruction: &Reconstruction,
) -> Result<(), crate::io::FileError> {
    crate::io::write_atomically(path, &to_binary_ply(reconstruction))
}
