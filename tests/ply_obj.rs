//! PLY in every encoding and type, ElasticFusion surfel maps byte for byte, OBJ, and the
//! reconstruction choice rule.

use std::fmt::Write as _;
use std::path::Path;

use glam::Vec3;
use kpa::io::ply::{parse_ply, to_binary_ply};
use kpa::io::reconstruction::{find_reconstructions, read_reconstruction};
use kpa::model::reconstruction::NormalSource;
use kpa::model::{Location, ReconstructionKind};

/// A unit square in z = 0 as two triangles (or one quad), written in many ways.
const SQUARE: [[f64; 3]; 4] = [
    [0.0, 0.0, 0.0],
    [1.0, 0.0, 0.0],
    [1.0, 1.0, 0.0],
    [0.0, 1.0, 0.0],
];

fn parse(
    bytes: &[u8],
) -> Result<(kpa::model::Reconstruction, Vec<kpa::model::Problem>), kpa::io::ply::PlyError> {
    parse_ply(Path::new("test.ply"), bytes)
}

#[test]
fn ascii_with_a_quad_comments_and_float_colours() {
    let text = "ply\r\nformat ascii 1.0\r\ncomment made by hand\r\nobj_info x\r\nelement vertex 4\r\n\
                property float x\r\nproperty float y\r\nproperty float z\r\n\
                property float red\r\nproperty float green\r\nproperty float blue\r\n\
                element face 1\r\nproperty list uchar int vertex_index\r\nend_header\r\n\
                0 0 0 1 0 0\r\n1 0 0 0 1 0\r\n1 1 0 0 0 1\r\n0 1 0 0.5 0.5 0.5\r\n4 0 1 2 3\r\n";
    let (mesh, problems) = parse(text.as_bytes()).unwrap();
    assert!(problems.is_empty());
    assert_eq!(mesh.kind, ReconstructionKind::Mesh);
    assert_eq!(mesh.triangles, vec![[0, 1, 2], [0, 2, 3]]);
    assert_eq!(mesh.colors_rgb.as_ref().unwrap()[3], [128, 128, 128]);
    assert_eq!(mesh.normal_source, NormalSource::ComputedFromFaces);
    assert!(mesh.normals.iter().all(|n| n.abs_diff_eq(Vec3::Z, 1e-6)));
}

/// Binary body writer for the tests: every scalar type, either endianness.
fn scalar(bytes: &mut Vec<u8>, kind: &str, value: f64, big_endian: bool) {
    let mut raw: Vec<u8> = match kind {
        "char" => vec![(value as i8) as u8],
        "uchar" => vec![value as u8],
        "short" => (value as i16).to_le_bytes().to_vec(),
        "ushort" => (value as u16).to_le_bytes().to_vec(),
        "int" => (value as i32).to_le_bytes().to_vec(),
        "uint" => (value as u32).to_le_bytes().to_vec(),
        "float" => (value as f32).to_le_bytes().to_vec(),
        "double" => value.to_le_bytes().to_vec(),
        other => panic!("unknown {other}"),
    };
    if big_endian {
        raw.reverse();
    }
    bytes.extend(raw);
}

fn binary_square(
    format: &str,
    position: &str,
    count: &str,
    index: &str,
    extra_element: bool,
) -> Vec<u8> {
    let big = format == "binary_big_endian";
    let mut header = format!(
        "ply\nformat {format} 1.0\nelement vertex 4\nproperty {position} x\nproperty {position} y\nproperty {position} z\n\
         property short unused\nproperty list uchar int junk\n"
    );
    if extra_element {
        header.push_str("element material 2\nproperty uchar id\nproperty list ushort uchar name\n");
    }
    let _ = write!(
        header,
        "element face 2\nproperty list {count} {index} vertex_indices\nend_header\n"
    );
    let mut bytes = header.into_bytes();
    for p in SQUARE {
        for v in p {
            scalar(&mut bytes, position, v * 2.0, big);
        }
        scalar(&mut bytes, "short", -7.0, big);
        scalar(&mut bytes, "uchar", 2.0, big);
        scalar(&mut bytes, "int", 11.0, big);
        scalar(&mut bytes, "int", 12.0, big);
    }
    if extra_element {
        for id in 0..2 {
            scalar(&mut bytes, "uchar", f64::from(id), big);
            scalar(&mut bytes, "ushort", 3.0, big);
            bytes.extend(b"abc");
        }
    }
    for face in [[0, 1, 2], [0, 2, 3]] {
        scalar(&mut bytes, count, 3.0, big);
        for i in face {
            scalar(&mut bytes, index, f64::from(i), big);
        }
    }
    bytes
}

#[test]
fn binary_both_endians_every_type_and_unknown_elements() {
    for format in ["binary_little_endian", "binary_big_endian"] {
        for position in [
            "float", "double", "short", "int", "char", "uchar", "ushort", "uint",
        ] {
            for (count, index) in [
                ("uchar", "int"),
                ("uchar", "uint"),
                ("ushort", "ushort"),
                ("int", "uint"),
                ("char", "short"),
            ] {
                let bytes = binary_square(format, position, count, index, position == "double");
                let (mesh, _) = parse(&bytes)
                    .unwrap_or_else(|e| panic!("{format} {position} {count} {index}: {e}"));
                assert_eq!(
                    mesh.triangles,
                    vec![[0, 1, 2], [0, 2, 3]],
                    "{format} {position}"
                );
                assert_eq!(
                    mesh.positions_m[2],
                    Vec3::new(2.0, 2.0, 0.0),
                    "{format} {position}"
                );
            }
        }
    }
}

/// ElasticFusion's `savePly`, byte for byte, written here independently of kpa's writer.
/// One surfel as ElasticFusion holds it: position, colour, internal normal, radius.
type Surfel = ([f32; 3], [u8; 3], [f32; 3], f32);

fn elastic_fusion_surfels(surfels: &[Surfel]) -> Vec<u8> {
    let mut bytes = Vec::new();
    bytes.extend_from_slice(b"ply");
    bytes.extend_from_slice(b"\nformat binary_little_endian 1.0");
    bytes.extend_from_slice(format!("\nelement vertex {}", surfels.len()).as_bytes());
    bytes.extend_from_slice(b"\nproperty float x\nproperty float y\nproperty float z");
    bytes.extend_from_slice(b"\nproperty uchar red\nproperty uchar green\nproperty uchar blue");
    bytes.extend_from_slice(b"\nproperty float nx\nproperty float ny\nproperty float nz");
    bytes.extend_from_slice(b"\nproperty float radius");
    bytes.extend_from_slice(b"\nend_header\n");
    for (position, color, internal_normal, radius) in surfels {
        for v in position {
            bytes.extend_from_slice(&v.to_le_bytes());
        }
        bytes.extend_from_slice(color);
        // ElasticFusion negates its internal normals when saving.
        for v in internal_normal {
            bytes.extend_from_slice(&(-v).to_le_bytes());
        }
        bytes.extend_from_slice(&radius.to_le_bytes());
    }
    bytes
}

#[test]
fn an_elastic_fusion_surfel_map_is_read_as_surfels_with_its_normals_and_radii() {
    let surfels = [
        ([0.1, 0.2, 1.0], [255, 0, 10], [0.0, 0.0, 1.0], 0.004),
        ([0.3, -0.2, 1.5], [1, 2, 3], [0.0, 0.6, 0.8], 0.006),
    ];
    let bytes = elastic_fusion_surfels(&surfels);
    let header_length = bytes.len() - 2 * 31;
    assert_eq!(&bytes[header_length - 11..header_length], b"end_header\n");
    let (map, problems) = parse(&bytes).unwrap();
    assert!(problems.is_empty());
    assert_eq!(map.kind, ReconstructionKind::Surfels);
    assert_eq!(map.normal_source, NormalSource::File);
    assert_eq!(map.positions_m[1], Vec3::new(0.3, -0.2, 1.5));
    assert_eq!(map.colors_rgb.as_ref().unwrap()[0], [255, 0, 10]);
    assert!(map.normals[1].abs_diff_eq(Vec3::new(0.0, -0.6, -0.8), 1e-6));
    assert_eq!(map.radii_m.as_ref().unwrap(), &vec![0.004, 0.006]);
    // kpa's writer produces exactly ElasticFusion's bytes for a surfel map.
    let ours = to_binary_ply(&map);
    assert_eq!(ours, bytes);
}

#[test]
fn a_header_that_promises_more_than_the_file_holds_is_named_with_the_offset() {
    let mut bytes = binary_square("binary_little_endian", "float", "uchar", "int", false);
    let text =
        String::from_utf8_lossy(&bytes).replace("element vertex 4", "element vertex 4000000000");
    bytes = text.into_bytes();
    let error = parse(&bytes).unwrap_err().to_string();
    assert!(
        error.contains("promises 4000000000 vertex records") && error.contains("byte offset"),
        "{error}"
    );

    let mut bytes = binary_square("binary_little_endian", "float", "uchar", "int", false);
    bytes.truncate(bytes.len() - 5);
    let error = parse(&bytes).unwrap_err().to_string();
    assert!(
        error.contains("test.ply") && error.contains("file ends here"),
        "{error}"
    );
    assert!(matches!(
        parse(&bytes).unwrap_err(),
        kpa::io::ply::PlyError::Data {
            location: Location::ByteOffset(_),
            ..
        }
    ));
}

#[test]
fn out_of_range_face_indices_and_empty_files_are_errors() {
    let text = "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\n\
                element face 1\nproperty list uchar int vertex_indices\nend_header\n0 0 0\n1 0 0\n0 1 0\n3 0 1 7\n";
    let error = parse(text.as_bytes()).unwrap_err().to_string();
    assert!(
        error.contains("face 0 refers to vertex 7") && error.contains("line 13"),
        "{error}"
    );

    let text = "ply\nformat ascii 1.0\nelement vertex 0\nproperty float x\nproperty float y\nproperty float z\nend_header\n";
    let error = parse(text.as_bytes()).unwrap_err().to_string();
    assert!(error.contains("empty reconstruction"), "{error}");

    for (bytes, wanted) in [
        (&b"solid x\n"[..], "not a PLY file"),
        (
            b"ply\nformat ascii 1.0\nelement vertex 1\n",
            "before `end_header`",
        ),
        (
            b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nend_header\n1\n",
            "no x, y, z",
        ),
        (b"ply\nformat binary 1.0\nend_header\n", "unknown format"),
        (
            b"ply\nformat ascii 1.0\nelement vertex 1\nproperty quad x\nend_header\n",
            "unknown type",
        ),
    ] {
        let error = parse(bytes).unwrap_err().to_string();
        assert!(error.contains(wanted), "{error}");
    }
}

#[test]
fn a_bare_point_cloud_gets_normals_facing_the_first_camera() {
    let mut text = String::from(
        "ply\nformat ascii 1.0\nelement vertex 400\nproperty float x\nproperty float y\nproperty float z\nend_header\n",
    );
    for i in 0..400 {
        let _ = writeln!(
            text,
            "{} {} 1.5",
            f64::from(i % 20) * 0.01,
            f64::from(i / 20) * 0.01
        );
    }
    let (cloud, _) = parse(text.as_bytes()).unwrap();
    assert_eq!(cloud.kind, ReconstructionKind::PointCloud);
    assert_eq!(cloud.normal_source, NormalSource::ComputedFromNeighbours);
    assert!(cloud.normals.iter().all(|n| n.abs_diff_eq(-Vec3::Z, 1e-4)));
}

#[test]
fn a_mesh_round_trips_through_the_binary_writer() {
    let mesh = kpa::synth::BoxScene::default().mesh(3);
    let (again, _) = parse(&to_binary_ply(&mesh)).unwrap();
    assert_eq!(again, mesh);
}

#[test]
fn obj_meshes_merge_objects_triangulate_and_keep_vertex_colours() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("scene.obj");
    std::fs::write(
        &path,
        "mtllib missing.mtl\no a\nv 0 0 0 1 0 0\nv 1 0 0 0 1 0\nv 1 1 0 0 0 1\nv 0 1 0 1 1 1\nf 1 2 3 4\n\
         o b\nv 0 0 1 0 0 0\nv 1 0 1 0 0 0\nv 0 1 1 0 0 0\nf 5 6 7\n",
    )
    .unwrap();
    let (mesh, _) = read_reconstruction(&path).unwrap();
    assert_eq!(mesh.kind, ReconstructionKind::Mesh);
    assert_eq!(mesh.positions_m.len(), 7);
    assert_eq!(mesh.triangles.len(), 3);
    assert_eq!(mesh.colors_rgb.as_ref().unwrap()[1], [0, 255, 0]);
    assert!(
        mesh.triangles
            .iter()
            .all(|t| t.iter().all(|&i| (i as usize) < mesh.positions_m.len()))
    );
    assert!(mesh.normals.iter().all(|n| n.abs_diff_eq(Vec3::Z, 1e-6)));

    std::fs::write(&path, "v 0 0 0\nf 1 2 3\n").unwrap();
    let error = read_reconstruction(&path).unwrap_err().to_string();
    assert!(error.contains("scene.obj"), "{error}");
}

#[test]
fn several_reconstructions_prefer_meshes_then_surfels_then_larger_files() {
    let dir = tempfile::tempdir().unwrap();
    let surfels = elastic_fusion_surfels(&[([0.0, 0.0, 1.0], [0, 0, 0], [0.0, 0.0, 1.0], 0.01)]);
    std::fs::write(dir.path().join("a_map.ply"), &surfels).unwrap();
    let small = to_binary_ply(&kpa::synth::BoxScene::default().mesh(1));
    let large = to_binary_ply(&kpa::synth::BoxScene::default().mesh(8));
    std::fs::write(dir.path().join("b_preview.ply"), small).unwrap();
    std::fs::write(dir.path().join("c_mesh.ply"), large).unwrap();
    std::fs::write(
        dir.path().join("d_broken.ply"),
        b"ply\nformat nonsense 1.0\n",
    )
    .unwrap();
    let (candidates, problems) = find_reconstructions(dir.path());
    let names: Vec<_> = candidates
        .iter()
        .map(|c| c.path.file_name().unwrap().to_str().unwrap())
        .collect();
    assert_eq!(names, ["c_mesh.ply", "b_preview.ply", "a_map.ply"]);
    assert_eq!(candidates[2].kind, ReconstructionKind::Surfels);
    assert_eq!(problems.len(), 1);
    assert!(problems[0].file.as_ref().unwrap().ends_with("d_broken.ply"));
}
