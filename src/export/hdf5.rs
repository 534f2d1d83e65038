//! A minimal HDF5 writer for the hourglass trainer's annotation files: a root group of
//! contiguous little-endian datasets whose bytes are copied from files already on disk,
//! so that a sequence of any length is written without holding its arrays in memory.
//!
//! The file follows the HDF5 file format specification 3.0 with the structures libhdf5
//! 1.8 and later read: superblock version 2, version 2 object headers, a compact
//! ("new-style") root group of hard links, and per dataset a simple dataspace, an IEEE
//! double or unsigned byte datatype, a fill value message and a contiguous layout.
//! Every superblock and object header carries the Jenkins lookup3 checksum the format
//! requires.

use std::io::Write as _;
use std::path::{Path, PathBuf};

/// What a dataset's elements are.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Element {
    /// IEEE 754 double, little-endian.
    F64,
    /// Unsigned 8-bit integer.
    U8,
}

impl Element {
    /// Bytes per element.
    #[must_use]
    pub fn size(self) -> u64 {
        match self {
            Self::F64 => 8,
            Self::U8 => 1,
        }
    }
}

/// One dataset of the root group, its bytes in a file (row-major, little-endian).
#[derive(Debug, Clone)]
pub struct Dataset {
    /// Its name in the root group.
    pub name: String,
    /// Element type.
    pub element: Element,
    /// Dimensions, slowest first.
    pub shape: Vec<u64>,
    /// The file holding exactly the dataset's bytes.
    pub data: PathBuf,
}

/// Writing an HDF5 file failed.
#[derive(Debug, thiserror::Error)]
pub enum Hdf5Error {
    /// Reading a data file or writing the output.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// What went wrong.
        source: std::io::Error,
    },
    /// A data file does not hold the bytes its shape needs.
    #[error("{}: {found} bytes, but dataset {name:?} of shape {shape:?} needs {needed}", path.display())]
    Size {
        /// The data file.
        path: PathBuf,
        /// The dataset.
        name: String,
        /// Its shape.
        shape: Vec<u64>,
        /// Bytes needed.
        needed: u64,
        /// Bytes found.
        found: u64,
    },
    /// A name longer than a link message's one-byte length field.
    #[error("dataset name {0:?} is longer than 255 bytes")]
    Name(String),
}

/// The address HDF5 uses for "none".
const UNDEFINED: u64 = u64::MAX;
/// Size of the version 2 superblock.
const SUPERBLOCK_BYTES: u64 = 48;

/// The lookup3 hash (`hashlittle`, Bob Jenkins 2006) with initial value 0: HDF5's
/// metadata checksum.
#[must_use]
pub fn lookup3(bytes: &[u8]) -> u32 {
    fn mix(a: &mut u32, b: &mut u32, c: &mut u32) {
        *a = a.wrapping_sub(*c);
        *a ^= c.rotate_left(4);
        *c = c.wrapping_add(*b);
        *b = b.wrapping_sub(*a);
        *b ^= a.rotate_left(6);
        *a = a.wrapping_add(*c);
        *c = c.wrapping_sub(*b);
        *c ^= b.rotate_left(8);
        *b = b.wrapping_add(*a);
        *a = a.wrapping_sub(*c);
        *a ^= c.rotate_left(16);
        *c = c.wrapping_add(*b);
        *b = b.wrapping_sub(*a);
        *b ^= a.rotate_left(19);
        *a = a.wrapping_add(*c);
        *c = c.wrapping_sub(*b);
        *c ^= b.rotate_left(4);
        *b = b.wrapping_add(*a);
    }
    fn final_mix(a: &mut u32, b: &mut u32, c: &mut u32) {
        *c ^= *b;
        *c = c.wrapping_sub(b.rotate_left(14));
        *a ^= *c;
        *a = a.wrapping_sub(c.rotate_left(11));
        *b ^= *a;
        *b = b.wrapping_sub(a.rotate_left(25));
        *c ^= *b;
        *c = c.wrapping_sub(b.rotate_left(16));
        *a ^= *c;
        *a = a.wrapping_sub(c.rotate_left(4));
        *b ^= *a;
        *b = b.wrapping_sub(a.rotate_left(14));
        *c ^= *b;
        *c = c.wrapping_sub(b.rotate_left(24));
    }
    let word = |chunk: &[u8]| {
        chunk
            .iter()
            .enumerate()
            .fold(0u32, |w, (i, byte)| w | u32::from(*byte) << (8 * i))
    };
    // The length enters modulo 2³², as in the reference's 32-bit arithmetic.
    let start = 0xdead_beef_u32.wrapping_add(bytes.len() as u32);
    let (mut a, mut b, mut c) = (start, start, start);
    let mut rest = bytes;
    while rest.len() > 12 {
        a = a.wrapping_add(word(&rest[0..4]));
        b = b.wrapping_add(word(&rest[4..8]));
        c = c.wrapping_add(word(&rest[8..12]));
        mix(&mut a, &mut b, &mut c);
        rest = &rest[12..];
    }
    if rest.is_empty() {
        return c;
    }
    a = a.wrapping_add(word(&rest[..rest.len().min(4)]));
    if rest.len() > 4 {
        b = b.wrapping_add(word(&rest[4..rest.len().min(8)]));
    }
    if rest.len() > 8 {
        c = c.wrapping_add(word(&rest[8..]));
    }
    final_mix(&mut a, &mut b, &mut c);
    c
}

/// A version 2 object header holding `messages` (type, data).
fn object_header(messages: &[(u8, Vec<u8>)]) -> Vec<u8> {
    let body: usize = messages.iter().map(|(_, data)| 4 + data.len()).sum();
    let mut header = b"OHDR".to_vec();
    header.push(2); // version
    header.push(0b10); // chunk 0's size in 4 bytes; no times, no attribute phase values
    header.extend_from_slice(&(body as u32).to_le_bytes());
    for (kind, data) in messages {
        header.push(*kind);
        header.extend_from_slice(&(data.len() as u16).to_le_bytes());
        header.push(0); // flags
        header.extend_from_slice(data);
    }
    let checksum = lookup3(&header);
    header.extend_from_slice(&checksum.to_le_bytes());
    header
}

fn dataspace(shape: &[u64]) -> Vec<u8> {
    let mut data = vec![2, shape.len() as u8, 0, 1]; // version 2, rank, no max dims, simple
    for dim in shape {
        data.extend_from_slice(&dim.to_le_bytes());
    }
    data
}

fn datatype(element: Element) -> Vec<u8> {
    match element {
        // Class 1 (floating point), version 1; little-endian, implied mantissa MSB, sign
        // at bit 63; size 8; offset 0, precision 64, exponent at 52 of 11 bits, mantissa
        // at 0 of 52 bits, bias 1023.
        Element::F64 => {
            let mut data = vec![0x11, 0x20, 63, 0];
            data.extend_from_slice(&8u32.to_le_bytes());
            data.extend_from_slice(&0u16.to_le_bytes());
            data.extend_from_slice(&64u16.to_le_bytes());
            data.extend_from_slice(&[52, 11, 0, 52]);
            data.extend_from_slice(&1023u32.to_le_bytes());
            data
        }
        // Class 0 (fixed point), version 1; little-endian, unsigned; size 1; offset 0,
        // precision 8.
        Element::U8 => {
            let mut data = vec![0x10, 0, 0, 0];
            data.extend_from_slice(&1u32.to_le_bytes());
            data.extend_from_slice(&0u16.to_le_bytes());
            data.extend_from_slice(&8u16.to_le_bytes());
            data
        }
    }
}

fn dataset_header(dataset: &Dataset, address: u64, size: u64) -> Vec<u8> {
    let mut layout = vec![3, 1]; // version 3, contiguous
    layout.extend_from_slice(&address.to_le_bytes());
    layout.extend_from_slice(&size.to_le_bytes());
    object_header(&[
        (0x01, dataspace(&dataset.shape)),
        (0x03, datatype(dataset.element)),
        // Version 3: allocated late, fill value written if set, none set.
        (0x05, vec![3, 0b1010]),
        (0x08, layout),
    ])
}

fn root_header(links: &[(&str, u64)]) -> Vec<u8> {
    // Link info: version 0, no creation order, no dense storage.
    let mut link_info = vec![0, 0];
    link_info.extend_from_slice(&UNDEFINED.to_le_bytes());
    link_info.extend_from_slice(&UNDEFINED.to_le_bytes());
    let mut messages = vec![(0x02, link_info), (0x0a, vec![0, 0])];
    for (name, address) in links {
        // Link: version 1, hard link, one-byte name length.
        let mut link = vec![1, 0, name.len() as u8];
        link.extend_from_slice(name.as_bytes());
        link.extend_from_slice(&address.to_le_bytes());
        messages.push((0x06, link));
    }
    object_header(&messages)
}

fn superblock(end_of_file: u64, root: u64) -> Vec<u8> {
    let mut block = b"\x89HDF\r\n\x1a\n".to_vec();
    block.extend_from_slice(&[2, 8, 8, 0]); // version 2, 8-byte offsets and lengths, flags
    block.extend_from_slice(&0u64.to_le_bytes()); // base address
    block.extend_from_slice(&UNDEFINED.to_le_bytes()); // no superblock extension
    block.extend_from_slice(&end_of_file.to_le_bytes());
    block.extend_from_slice(&root.to_le_bytes());
    let checksum = lookup3(&block);
    block.extend_from_slice(&checksum.to_le_bytes());
    block
}

/// Writes `path` with `datasets` in its root group, copying each one's bytes from its
/// data file (which must hold exactly `shape`'s product × element size bytes).
pub fn write_hdf5(path: &Path, datasets: &[Dataset]) -> Result<(), Hdf5Error> {
    let mut sizes = Vec::with_capacity(datasets.len());
    for dataset in datasets {
        if dataset.name.len() > 255 {
            return Err(Hdf5Error::Name(dataset.name.clone()));
        }
        let needed = dataset.shape.iter().product::<u64>() * dataset.element.size();
        let found = std::fs::metadata(&dataset.data)
            .map_err(|source| Hdf5Error::Io {
                path: dataset.data.clone(),
                source,
            })?
            .len();
        if found != needed {
            return Err(Hdf5Error::Size {
                path: dataset.data.clone(),
                name: dataset.name.clone(),
                shape: dataset.shape.clone(),
                needed,
                found,
            });
        }
        sizes.push(needed);
    }
    // Layout: superblock, root group, dataset headers, then the data in order. The
    // headers' sizes do not depend on the addresses they hold.
    let placeholder: Vec<(&str, u64)> = datasets.iter().map(|d| (d.name.as_str(), 0)).collect();
    let root_address = SUPERBLOCK_BYTES;
    let mut next = root_address + root_header(&placeholder).len() as u64;
    let mut header_addresses = Vec::with_capacity(datasets.len());
    for dataset in datasets {
        header_addresses.push(next);
        next += dataset_header(dataset, 0, 0).len() as u64;
    }
    let mut headers = Vec::with_capacity(datasets.len());
    for (dataset, size) in datasets.iter().zip(&sizes) {
        // Empty datasets have no storage.
        let address = if *size == 0 { UNDEFINED } else { next };
        headers.push(dataset_header(dataset, address, *size));
        next += size;
    }
    let links: Vec<(&str, u64)> = datasets
        .iter()
        .zip(&header_addresses)
        .map(|(d, a)| (d.name.as_str(), *a))
        .collect();
    let io = |source| Hdf5Error::Io {
        path: path.to_owned(),
        source,
    };
    let file = std::fs::File::create(path).map_err(io)?;
    let mut out = std::io::BufWriter::new(file);
    out.write_all(&superblock(next, root_address)).map_err(io)?;
    out.write_all(&root_header(&links)).map_err(io)?;
    for header in &headers {
        out.write_all(header).map_err(io)?;
    }
    for dataset in datasets {
        let mut data = std::fs::File::open(&dataset.data).map_err(|source| Hdf5Error::Io {
            path: dataset.data.clone(),
            source,
        })?;
        std::io::copy(&mut data, &mut out).map_err(io)?;
    }
    out.flush().map_err(io)?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lookup3_matches_the_reference_values() {
        // From the self-test of Jenkins' lookup3.c.
        assert_eq!(lookup3(b""), 0xdead_beef);
        assert_eq!(lookup3(b"Four score and seven years ago"), 0x1777_0551);
    }

    fn data_file(dir: &Path, name: &str, bytes: &[u8]) -> PathBuf {
        let path = dir.join(name);
        std::fs::write(&path, bytes).unwrap();
        path
    }

    #[test]
    fn an_independent_reader_reads_back_shapes_and_values() {
        let dir = tempfile::tempdir().unwrap();
        let part: Vec<f64> = (0..3 * 4 * 2).map(|i| f64::from(i) * 0.5 - 3.0).collect();
        let visible: Vec<u8> = (0..3 * 4).map(|i| (i % 2) as u8).collect();
        let scale = [1.25, f64::MAX, -0.0];
        let bytes =
            |values: &[f64]| -> Vec<u8> { values.iter().flat_map(|v| v.to_le_bytes()).collect() };
        let datasets = vec![
            Dataset {
                name: "part".to_owned(),
                element: Element::F64,
                shape: vec![3, 4, 2],
                data: data_file(dir.path(), "part", &bytes(&part)),
            },
            Dataset {
                name: "visible".to_owned(),
                element: Element::U8,
                shape: vec![3, 4],
                data: data_file(dir.path(), "visible", &visible),
            },
            Dataset {
                name: "scale".to_owned(),
                element: Element::F64,
                shape: vec![3],
                data: data_file(dir.path(), "scale", &bytes(&scale)),
            },
            Dataset {
                name: "empty".to_owned(),
                element: Element::F64,
                shape: vec![0, 2],
                data: data_file(dir.path(), "empty", &[]),
            },
        ];
        let path = dir.path().join("annot.h5");
        write_hdf5(&path, &datasets).unwrap();
        let file = hdf5_pure::File::open(&path).unwrap();
        let read = file.dataset("part").unwrap();
        assert_eq!(read.shape().unwrap(), vec![3, 4, 2]);
        assert_eq!(read.read_f64().unwrap(), part);
        let read = file.dataset("visible").unwrap();
        assert_eq!(read.shape().unwrap(), vec![3, 4]);
        assert_eq!(read.read_raw().unwrap(), visible);
        let read = file.dataset("scale").unwrap().read_f64().unwrap();
        assert_eq!(read[..2], scale[..2]);
        assert!(read[2] == 0.0 && read[2].is_sign_negative());
        assert_eq!(file.dataset("empty").unwrap().shape().unwrap(), vec![0, 2]);
    }

    #[test]
    fn a_mismatched_data_file_is_refused_with_its_name() {
        let dir = tempfile::tempdir().unwrap();
        let data = dir.path().join("part.bin");
        std::fs::write(&data, [0u8; 12]).unwrap();
        let error = write_hdf5(
            &dir.path().join("a.h5"),
            &[Dataset {
                name: "part".to_owned(),
                element: Element::F64,
                shape: vec![1, 2],
                data: data.clone(),
            }],
        )
        .unwrap_err();
        let message = error.to_string();
        assert!(
            message.contains("part.bin") && message.contains("needs 16"),
            "{message}"
        );
    }
}
