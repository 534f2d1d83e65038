//! ElasticFusion's raw `.klg` log (FORMATS.md): little endian, no padding.
//!
//! ```text
//! int32 num_frames
//! repeat: int64 timestamp_us, int32 depth_size, int32 image_size, depth bytes, image bytes
//! ```
//! Depth is raw uint16 millimetres when `depth_size == W·H·2`, zlib otherwise. The image is
//! raw RGB when `image_size == W·H·3`, JPEG when > 0 (with red and blue swapped by the
//! logger, so they are swapped back after decoding), a black frame when 0. The resolution
//! is not stored; ElasticFusion assumes 640×480.
//!
//! Opening a log indexes the frame offsets in one pass over the headers, seeking past the
//! payloads; frames are read on demand, so a log is never loaded whole.

use std::fs::File;
use std::io::{Read as _, Seek as _, SeekFrom, Write as _};
use std::path::{Path, PathBuf};

use crate::model::{DepthImage, RgbImage};

/// Raw depth units per metre in a `.klg` (millimetres).
pub const KLG_DEPTH_UNITS_PER_M: f64 = 1000.0;

/// Bytes of a frame header: timestamp, depth size, image size.
const FRAME_HEADER_BYTES: u64 = 16;

/// Where a frame lies in the log.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct KlgFrameEntry {
    /// Microseconds, as logged.
    pub timestamp_us: i64,
    /// Byte offset of the frame header.
    pub header_offset: u64,
    /// Bytes of (possibly compressed) depth.
    pub depth_size: u32,
    /// Bytes of the image (0 = no colour).
    pub image_size: u32,
}

impl KlgFrameEntry {
    /// Timestamp in seconds.
    #[must_use]
    pub fn timestamp_s(&self) -> f64 {
        self.timestamp_us as f64 / 1e6
    }
}

/// A `.klg` file could not be (fully) used.
#[derive(Debug, thiserror::Error)]
pub enum KlgError {
    /// The OS failed to open or read the file.
    #[error("{}: {source}", path.display())]
    Io {
        /// The log.
        path: PathBuf,
        /// What the OS said.
        source: std::io::Error,
    },
    /// The file ends or is inconsistent at a frame; frames before it are usable.
    #[error("{}: frame {frame} at byte offset {offset}: {message}", path.display())]
    Damaged {
        /// The log.
        path: PathBuf,
        /// 0-based frame.
        frame: usize,
        /// Byte offset of the damage.
        offset: u64,
        /// What is wrong.
        message: String,
    },
    /// The file is not a log at all.
    #[error("{}: not a .klg log: {message}", path.display())]
    NotALog {
        /// The file.
        path: PathBuf,
        /// Why.
        message: String,
    },
}

/// An indexed `.klg` log.
#[derive(Debug)]
pub struct KlgLog {
    path: PathBuf,
    file: File,
    /// Frame resolution (not stored in the file).
    pub width_px: u32,
    /// Frame resolution (not stored in the file).
    pub height_px: u32,
    /// The frames that are whole, in file order.
    pub frames: Vec<KlgFrameEntry>,
    /// `num_frames` as the header states it.
    pub declared_frames: i32,
    /// Set when the file is damaged after `frames`: the error that stopped indexing.
    pub damage: Option<KlgError>,
}

impl KlgLog {
    /// Opens and indexes a log with the given resolution. A damaged tail is not an error:
    /// the whole frames before it are indexed and `damage` says where and why it stopped.
    pub fn open(path: &Path, width_px: u32, height_px: u32) -> Result<Self, KlgError> {
        let io = |source| KlgError::Io {
            path: path.to_owned(),
            source,
        };
        let mut file = File::open(path).map_err(io)?;
        let file_len = file.metadata().map_err(io)?.len();
        let mut reader = std::io::BufReader::new(&mut file);
        let mut count = [0u8; 4];
        reader
            .read_exact(&mut count)
            .map_err(|_| KlgError::NotALog {
                path: path.to_owned(),
                message: format!("{file_len} bytes is too short for the frame count"),
            })?;
        let declared_frames = i32::from_le_bytes(count);
        if declared_frames < 0 {
            return Err(KlgError::NotALog {
                path: path.to_owned(),
                message: format!("negative frame count {declared_frames}"),
            });
        }
        let mut frames = Vec::new();
        let mut damage = None;
        let mut offset = 4u64;
        let damaged = |frame: usize, offset: u64, message: String| KlgError::Damaged {
            path: path.to_owned(),
            frame,
            offset,
            message,
        };
        for frame in 0..declared_frames as usize {
            if offset + FRAME_HEADER_BYTES > file_len {
                damage = Some(damaged(
                    frame,
                    offset,
                    format!(
                        "file ends ({file_len} bytes) inside the frame header; the header promised {declared_frames} frames"
                    ),
                ));
                break;
            }
            let mut header = [0u8; FRAME_HEADER_BYTES as usize];
            reader.seek(SeekFrom::Start(offset)).map_err(io)?;
            reader.read_exact(&mut header).map_err(io)?;
            let timestamp_us = i64::from_le_bytes(header[0..8].try_into().unwrap_or_default());
            let depth_size = i32::from_le_bytes(header[8..12].try_into().unwrap_or_default());
            let image_size = i32::from_le_bytes(header[12..16].try_into().unwrap_or_default());
            if depth_size <= 0 || image_size < 0 {
                damage = Some(damaged(
                    frame,
                    offset,
                    format!("invalid sizes (depth {depth_size}, image {image_size} bytes)"),
                ));
                break;
            }
            let end = offset + FRAME_HEADER_BYTES + depth_size as u64 + image_size as u64;
            if end > file_len {
                damage = Some(damaged(
                    frame,
                    offset,
                    format!(
                        "frame needs {} bytes up to offset {end}, but the file ends at {file_len}",
                        end - offset
                    ),
                ));
                break;
            }
            frames.push(KlgFrameEntry {
                timestamp_us,
                header_offset: offset,
                depth_size: depth_size as u32,
                image_size: image_size as u32,
            });
            offset = end;
        }
        drop(reader);
        Ok(Self {
            path: path.to_owned(),
            file,
            width_px,
            height_px,
            frames,
            declared_frames,
            damage,
        })
    }

    /// The log's path.
    #[must_use]
    pub fn path(&self) -> &Path {
        &self.path
    }

    fn read_at(&self, offset: u64, length: usize) -> std::io::Result<Vec<u8>> {
        let mut bytes = vec![0u8; length];
        #[cfg(unix)]
        {
            use std::os::unix::fs::FileExt as _;
            self.file.read_exact_at(&mut bytes, offset)?;
        }
        #[cfg(windows)]
        {
            use std::os::windows::fs::FileExt as _;
            let mut done = 0;
            while done < length {
                let n = self
                    .file
                    .seek_read(&mut bytes[done..], offset + done as u64)?;
                if n == 0 {
                    return Err(std::io::ErrorKind::UnexpectedEof.into());
                }
                done += n;
            }
        }
        Ok(bytes)
    }

    fn entry(&self, frame: usize) -> Result<&KlgFrameEntry, KlgError> {
        self.frames.get(frame).ok_or_else(|| KlgError::Damaged {
            path: self.path.clone(),
            frame,
            offset: 0,
            message: format!(
                "no such frame: the log has {} whole frames",
                self.frames.len()
            ),
        })
    }

    /// Reads a frame's depth in raw millimetres.
    pub fn read_depth_raw(&self, frame: usize) -> Result<Vec<u16>, KlgError> {
        let entry = *self.entry(frame)?;
        let payload_offset = entry.header_offset + FRAME_HEADER_BYTES;
        let bytes = self
            .read_at(payload_offset, entry.depth_size as usize)
            .map_err(|source| KlgError::Io {
                path: self.path.clone(),
                source,
            })?;
        let pixels = self.width_px as usize * self.height_px as usize;
        let damaged = |message: String| KlgError::Damaged {
            path: self.path.clone(),
            frame,
            offset: payload_offset,
            message,
        };
        let raw = if bytes.len() == pixels * 2 {
            bytes
        } else {
            let mut decoder =
                flate2::read::ZlibDecoder::new(bytes.as_slice()).take(pixels as u64 * 2 + 1);
            let mut raw = Vec::with_capacity(pixels * 2);
            decoder.read_to_end(&mut raw).map_err(|e| {
                damaged(format!(
                    "depth is neither {} raw bytes nor valid zlib: {e}",
                    pixels * 2
                ))
            })?;
            if raw.len() != pixels * 2 {
                return Err(damaged(format!(
                    "depth decompresses to {} bytes, expected {} for {}×{}",
                    raw.len(),
                    pixels * 2,
                    self.width_px,
                    self.height_px
                )));
            }
            raw
        };
        Ok(raw
            .chunks_exact(2)
            .map(|pair| u16::from_le_bytes([pair[0], pair[1]]))
            .collect())
    }

    /// Reads a frame's depth in metres (0 = no measurement).
    pub fn read_depth(&self, frame: usize) -> Result<DepthImage, KlgError> {
        let raw = self.read_depth_raw(frame)?;
        Ok(crate::io::depth_png::depth_from_raw(
            self.width_px,
            self.height_px,
            &raw,
            KLG_DEPTH_UNITS_PER_M,
        ))
    }

    /// Reads a frame's colour as RGB; `Ok(None)` for a frame logged without colour.
    pub fn read_rgb(&self, frame: usize) -> Result<Option<RgbImage>, KlgError> {
        let entry = *self.entry(frame)?;
        if entry.image_size == 0 {
            return Ok(None);
        }
        let offset = entry.header_offset + FRAME_HEADER_BYTES + u64::from(entry.depth_size);
        let bytes = self
            .read_at(offset, entry.image_size as usize)
            .map_err(|source| KlgError::Io {
                path: self.path.clone(),
                source,
            })?;
        let pixels = self.width_px as usize * self.height_px as usize;
        if bytes.len() == pixels * 3 {
            return Ok(Some(RgbImage {
                width_px: self.width_px,
                height_px: self.height_px,
                rgb: bytes,
            }));
        }
        let damaged = |message: String| KlgError::Damaged {
            path: self.path.clone(),
            frame,
            offset,
            message,
        };
        let decoded = crate::io::depth_png::decode_bytes(&self.path, &bytes)
            .map_err(|e| {
                damaged(format!(
                    "image is neither raw RGB nor a decodable JPEG: {e}"
                ))
            })?
            .into_rgb8();
        if decoded.width() != self.width_px || decoded.height() != self.height_px {
            return Err(damaged(format!(
                "JPEG is {}×{}, the log's frames are {}×{}",
                decoded.width(),
                decoded.height(),
                self.width_px,
                self.height_px
            )));
        }
        let mut rgb = decoded.into_raw();
        swap_red_blue(&mut rgb);
        Ok(Some(RgbImage {
            width_px: self.width_px,
            height_px: self.height_px,
            rgb,
        }))
    }

    /// The size of the first JPEG frame, if any: logs from other cameras are not 640×480.
    #[must_use]
    pub fn jpeg_resolution(path: &Path) -> Option<(u32, u32)> {
        let log = Self::open(path, 0, 0).ok()?;
        let entry = log.frames.iter().find(|e| e.image_size > 0)?;
        let offset = entry.header_offset + FRAME_HEADER_BYTES + u64::from(entry.depth_size);
        let bytes = log.read_at(offset, entry.image_size as usize).ok()?;
        let reader = image::ImageReader::new(std::io::Cursor::new(bytes))
            .with_guessed_format()
            .ok()?;
        if reader.format() != Some(image::ImageFormat::Jpeg) {
            return None;
        }
        reader.into_dimensions().ok()
    }
}

fn swap_red_blue(rgb: &mut [u8]) {
    for pixel in rgb.chunks_exact_mut(3) {
        pixel.swap(0, 2);
    }
}

/// How a frame's depth is stored in a log being written.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum KlgDepthEncoding {
    /// Uncompressed uint16.
    Raw,
    /// zlib, as Logger2 writes it.
    Zlib,
}

/// How a frame's colour is stored in a log being written.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum KlgImageEncoding {
    /// Uncompressed RGB888.
    Raw,
    /// JPEG with red and blue swapped, as Logger2 writes it.
    Jpeg,
    /// No colour (a black frame in ElasticFusion).
    None,
}

/// One frame to write.
#[derive(Debug, Clone, Copy)]
pub struct KlgFrameToWrite<'a> {
    /// Microseconds.
    pub timestamp_us: i64,
    /// Raw depth in millimetres, W·H values.
    pub depth_mm: &'a [u16],
    /// RGB bytes, 3·W·H.
    pub rgb: &'a [u8],
}

/// Writes a log as Logger2 does, with the chosen encodings.
pub fn write_klg(
    path: &Path,
    width_px: u32,
    height_px: u32,
    frames: &[KlgFrameToWrite<'_>],
    depth_encoding: KlgDepthEncoding,
    image_encoding: KlgImageEncoding,
) -> Result<(), KlgError> {
    let io = |source| KlgError::Io {
        path: path.to_owned(),
        source,
    };
    let mut out = std::io::BufWriter::new(File::create(path).map_err(io)?);
    let count = i32::try_from(frames.len()).map_err(|_| KlgError::NotALog {
        path: path.to_owned(),
        message: "too many frames".to_owned(),
    })?;
    out.write_all(&count.to_le_bytes()).map_err(io)?;
    for frame in frames {
        let depth_bytes: Vec<u8> = frame
            .depth_mm
            .iter()
            .flat_map(|d| d.to_le_bytes())
            .collect();
        let depth = match depth_encoding {
            KlgDepthEncoding::Raw => depth_bytes,
            KlgDepthEncoding::Zlib => {
                let mut encoder =
                    flate2::write::ZlibEncoder::new(Vec::new(), flate2::Compression::fast());
                encoder.write_all(&depth_bytes).map_err(io)?;
                encoder.finish().map_err(io)?
            }
        };
        let image = match image_encoding {
            KlgImageEncoding::Raw => frame.rgb.to_vec(),
            KlgImageEncoding::None => Vec::new(),
            KlgImageEncoding::Jpeg => {
                let mut swapped = frame.rgb.to_vec();
                swap_red_blue(&mut swapped);
                let mut jpeg = Vec::new();
                image::codecs::jpeg::JpegEncoder::new_with_quality(&mut jpeg, 90)
                    .encode(
                        &swapped,
                        width_px,
                        height_px,
                        image::ExtendedColorType::Rgb8,
                    )
                    .map_err(|e| io(std::io::Error::other(e.to_string())))?;
                jpeg
            }
        };
        out.write_all(&frame.timestamp_us.to_le_bytes())
            .map_err(io)?;
        out.write_all(&(depth.len() as i32).to_le_bytes())
            .map_err(io)?;
        out.write_all(&(image.len() as i32).to_le_bytes())
            .map_err(io)?;
        out.write_all(&depth).map_err(io)?;
        out.write_all(&image).map_err(io)?;
    }
    out.flush().map_err(io)
}
