//! Images to packed RGB8: JPEG/PNG size from the header alone, full JPEG/PNG decode, and raw-image
//! conversion (colour, mono and depth encodings). Must not resample, tile or upload images.
//!
//! Sizes are checked before anything is allocated: a side over [`MAX_SIDE`] px or more than
//! [`MAX_PIXELS`] pixels is refused. Grey encodings map to R = G = B:
//! - `mono8` / `8UC1`: as is;
//! - `mono16`: `round(v * 255 / 65535)` (a linear intensity image);
//! - `16UC1` (depth, usually mm) and `32FC1` (depth, usually m): the valid pixels (non-zero; for
//!   `32FC1` finite and > 0) map linearly from the image's minimum to its maximum onto 1..=255 (all 255
//!   when they are equal), invalid pixels are 0 (black).

use std::io::Cursor;

use crate::msgs::types::{CompressedImage, Image};
use crate::{Error, Result};

/// Largest accepted width or height, px.
pub const MAX_SIDE: u32 = 32_768;
/// Largest accepted pixel count (16384 x 16384; the Insta360 X4's largest photo is 11904 x 5952).
pub const MAX_PIXELS: u64 = 1 << 28;

/// A packed RGB8 image: row-major, row 0 at the top, `data.len() == width * height * 3`.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Rgb8Image {
    pub width: u32,
    pub height: u32,
    pub data: Vec<u8>,
}

/// The container of a compressed image, detected from its first bytes (not from the `format` string,
/// which ROS writes in several styles such as `"rgb8; jpeg compressed bgr8"`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum CompressedFormat {
    Jpeg,
    Png,
}

const PNG_SIGNATURE: [u8; 8] = [0x89, b'P', b'N', b'G', 0x0d, 0x0a, 0x1a, 0x0a];

/// Detects JPEG or PNG from the magic bytes.
pub fn compressed_format(image: &CompressedImage<'_>) -> Result<CompressedFormat> {
    let data = image.data;
    if data.starts_with(&[0xff, 0xd8]) {
        return Ok(CompressedFormat::Jpeg);
    }
    if data.starts_with(&PNG_SIGNATURE) {
        return Ok(CompressedFormat::Png);
    }
    if data.len() < PNG_SIGNATURE.len() {
        return Err(Error::Truncated {
            what: format!("compressed image (format {:?}) magic bytes", image.format),
            offset: 0,
            needed: PNG_SIGNATURE.len(),
            len: data.len(),
        });
    }
    let format = image.format.to_ascii_lowercase();
    if format.contains("jpeg") || format.contains("jpg") || format.contains("png") {
        Err(Error::InvalidValue {
            what: format!("compressed image data of format {:?} (no JPEG or PNG signature)", image.format),
            value: format!("first bytes {:02x?}", &data[..8]),
        })
    } else {
        Err(Error::UnsupportedEncoding { encoding: image.format.clone() })
    }
}

/// (width, height) in px from the JPEG SOF or PNG IHDR header, without decoding pixels.
pub fn image_size(image: &CompressedImage<'_>) -> Result<(u32, u32)> {
    let (width, height) = match compressed_format(image)? {
        CompressedFormat::Jpeg => jpeg_size(image.data)?,
        CompressedFormat::Png => png_size(image.data)?,
    };
    check_size(width, height)?;
    Ok((width, height))
}

fn be16(data: &[u8], offset: usize, what: &str) -> Result<u16> {
    match data.get(offset..offset + 2) {
        Some(b) => Ok(u16::from_be_bytes([b[0], b[1]])),
        None => Err(Error::Truncated { what: what.to_owned(), offset, needed: 2, len: data.len() }),
    }
}

fn be32(data: &[u8], offset: usize, what: &str) -> Result<u32> {
    match data.get(offset..offset + 4) {
        Some(b) => Ok(u32::from_be_bytes([b[0], b[1], b[2], b[3]])),
        None => Err(Error::Truncated { what: what.to_owned(), offset, needed: 4, len: data.len() }),
    }
}

/// Walks the JPEG marker segments up to the first start-of-frame.
fn jpeg_size(data: &[u8]) -> Result<(u32, u32)> {
    let truncated = |offset: usize| Error::Truncated {
        what: "JPEG marker".to_owned(),
        offset,
        needed: 1,
        len: data.len(),
    };
    let mut pos = 2; // after SOI
    loop {
        match data.get(pos) {
            Some(0xff) => {}
            Some(&other) => {
                return Err(Error::InvalidValue {
                    what: format!("JPEG: marker expected at offset {pos}"),
                    value: format!("{other:#04x}"),
                });
            }
            None => return Err(truncated(pos)),
        }
        // Any number of 0xff fill bytes may precede a marker code.
        while data.get(pos) == Some(&0xff) {
            pos += 1;
        }
        let Some(&marker) = data.get(pos) else { return Err(truncated(pos)) };
        pos += 1;
        match marker {
            // Standalone markers carry no length: TEM, RSTn, SOI.
            0x01 | 0xd0..=0xd8 => continue,
            // SOF0..SOF15 except DHT (c4), JPG (c8) and DAC (cc): length, precision, height, width.
            0xc0..=0xcf if !matches!(marker, 0xc4 | 0xc8 | 0xcc) => {
                let height = be16(data, pos + 3, "JPEG SOF height")?;
                let width = be16(data, pos + 5, "JPEG SOF width")?;
                if width == 0 || height == 0 {
                    // Height 0 defers to a DNL marker after the first scan, which this reader does not follow.
                    return Err(Error::InvalidValue {
                        what: "JPEG SOF size (width x height)".to_owned(),
                        value: format!("{width} x {height}"),
                    });
                }
                return Ok((u32::from(width), u32::from(height)));
            }
            0xd9 | 0xda => {
                return Err(Error::InvalidValue {
                    what: "JPEG: no start-of-frame before".to_owned(),
                    value: if marker == 0xd9 {
                        "end of image".to_owned()
                    } else {
                        "start of scan".to_owned()
                    },
                });
            }
            _ => {
                let len = be16(data, pos, "JPEG segment length")?;
                if len < 2 {
                    return Err(Error::InvalidValue {
                        what: format!("JPEG segment length of marker {marker:#04x} at offset {pos}"),
                        value: len.to_string(),
                    });
                }
                pos += usize::from(len);
            }
        }
    }
}

fn png_size(data: &[u8]) -> Result<(u32, u32)> {
    // Signature, then the IHDR chunk: length (13), type, width, height (big-endian).
    match data.get(12..16) {
        Some(b"IHDR") => {}
        Some(other) => {
            return Err(Error::InvalidValue {
                what: "PNG: first chunk (must be IHDR)".to_owned(),
                value: String::from_utf8_lossy(other).into_owned(),
            });
        }
        None => {
            return Err(Error::Truncated {
                what: "PNG IHDR".to_owned(),
                offset: 12,
                needed: 4,
                len: data.len(),
            });
        }
    }
    let width = be32(data, 16, "PNG IHDR width")?;
    let height = be32(data, 20, "PNG IHDR height")?;
    Ok((width, height))
}

/// Refuses empty, oversized or absurd images before any allocation.
fn check_size(width: u32, height: u32) -> Result<()> {
    if width == 0 || height == 0 || width > MAX_SIDE || height > MAX_SIDE {
        return Err(Error::InvalidValue {
            what: format!("image size (each side 1..={MAX_SIDE} px)"),
            value: format!("{width} x {height}"),
        });
    }
    let pixels = u64::from(width) * u64::from(height);
    if pixels > MAX_PIXELS {
        return Err(Error::InvalidValue {
            what: format!("image pixel count (at most {MAX_PIXELS})"),
            value: format!("{width} x {height} = {pixels}"),
        });
    }
    Ok(())
}

/// Decodes a JPEG or PNG into RGB8 (grey, alpha and 16-bit images are converted by the `image` crate).
pub fn decode_rgb8(image: &CompressedImage<'_>) -> Result<Rgb8Image> {
    let format = compressed_format(image)?;
    let (width, height) = image_size(image)?;
    let (image_format, name) = match format {
        CompressedFormat::Jpeg => (image::ImageFormat::Jpeg, "JPEG"),
        CompressedFormat::Png => (image::ImageFormat::Png, "PNG"),
    };
    let mut limits = image::Limits::default();
    limits.max_image_width = Some(MAX_SIDE);
    limits.max_image_height = Some(MAX_SIDE);
    // RGBA16 is the widest thing a decoder may produce: 8 bytes per pixel.
    limits.max_alloc = Some(MAX_PIXELS * 8);
    let mut reader = image::ImageReader::new(Cursor::new(image.data));
    reader.set_format(image_format);
    reader.limits(limits);
    let decode_error =
        |e: image::ImageError| Error::ImageDecode { format: name.to_owned(), reason: e.to_string() };
    let decoded = reader.decode().map_err(decode_error)?;
    if (decoded.width(), decoded.height()) != (width, height) {
        return Err(Error::ImageDecode {
            format: name.to_owned(),
            reason: format!(
                "header says {width} x {height} but the decoder produced {} x {}",
                decoded.width(),
                decoded.height()
            ),
        });
    }
    let rgb = decoded.into_rgb8();
    Ok(Rgb8Image { width, height, data: rgb.into_raw() })
}

/// Bytes per pixel of the raw encodings [`image_to_rgb8`] converts.
pub fn bytes_per_pixel(encoding: &str) -> Option<u32> {
    Some(match encoding {
        "mono8" | "8UC1" => 1,
        "mono16" | "16UC1" => 2,
        "rgb8" | "bgr8" => 3,
        "rgba8" | "bgra8" | "32FC1" => 4,
        _ => return None,
    })
}

/// Converts a raw image to packed RGB8, checking `step` and the data size first.
pub fn image_to_rgb8(image: &Image<'_>) -> Result<Rgb8Image> {
    let bpp = bytes_per_pixel(&image.encoding)
        .ok_or_else(|| Error::UnsupportedEncoding { encoding: image.encoding.clone() })?;
    check_size(image.width, image.height)?;
    let (width, height) = (image.width as usize, image.height as usize);
    let row_bytes = width * bpp as usize;
    let step = image.step as usize;
    if step < row_bytes {
        return Err(Error::InvalidValue {
            what: format!("{} image step (width {width} x {bpp} bytes = {row_bytes})", image.encoding),
            value: step.to_string(),
        });
    }
    // The last row needs no padding.
    let needed = step * (height - 1) + row_bytes;
    if image.data.len() < needed {
        return Err(Error::Truncated {
            what: format!("{} image data ({width} x {height}, step {step})", image.encoding),
            offset: 0,
            needed,
            len: image.data.len(),
        });
    }
    let rows = || (0..height).map(|y| &image.data[y * step..y * step + row_bytes]);
    let be = image.is_bigendian;
    let mut data = Vec::with_capacity(width * height * 3);
    match image.encoding.as_str() {
        "rgb8" => rows().for_each(|row| data.extend_from_slice(row)),
        "bgr8" => {
            rows().flat_map(|r| r.chunks_exact(3)).for_each(|p| data.extend_from_slice(&[p[2], p[1], p[0]]))
        }
        "rgba8" => rows().flat_map(|r| r.chunks_exact(4)).for_each(|p| data.extend_from_slice(&p[..3])),
        "bgra8" => {
            rows().flat_map(|r| r.chunks_exact(4)).for_each(|p| data.extend_from_slice(&[p[2], p[1], p[0]]))
        }
        "mono8" | "8UC1" => rows().flatten().for_each(|&v| data.extend_from_slice(&[v, v, v])),
        "mono16" => {
            for v in rows().flat_map(|r| r.chunks_exact(2)).map(|p| u16_at(p, be)) {
                let grey = ((u32::from(v) * 255 + 32_767) / 65_535) as u8;
                data.extend_from_slice(&[grey, grey, grey]);
            }
        }
        "16UC1" => {
            let depth = |p: &[u8]| Some(u16_at(p, be)).filter(|&v| v != 0).map(f64::from);
            normalise_depth(rows().flat_map(|r| r.chunks_exact(2)).map(depth), &mut data);
        }
        "32FC1" => {
            let depth = |p: &[u8]| {
                let bytes = [p[0], p[1], p[2], p[3]];
                let v = if be { f32::from_be_bytes(bytes) } else { f32::from_le_bytes(bytes) };
                Some(f64::from(v)).filter(|v| v.is_finite() && *v > 0.0)
            };
            normalise_depth(rows().flat_map(|r| r.chunks_exact(4)).map(depth), &mut data);
        }
        other => return Err(Error::UnsupportedEncoding { encoding: other.to_owned() }),
    }
    Ok(Rgb8Image { width: image.width, height: image.height, data })
}

fn u16_at(p: &[u8], big_endian: bool) -> u16 {
    if big_endian { u16::from_be_bytes([p[0], p[1]]) } else { u16::from_le_bytes([p[0], p[1]]) }
}

/// Valid depths map linearly min..max -> 1..=255, invalid ones (`None`) to 0.
fn normalise_depth(depths: impl Iterator<Item = Option<f64>> + Clone, out: &mut Vec<u8>) {
    let (min, max) = depths
        .clone()
        .flatten()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), d| (lo.min(d), hi.max(d)));
    for depth in depths {
        let grey = match depth {
            None => 0,
            Some(_) if max <= min => 255,
            Some(d) => (1.0 + 254.0 * (d - min) / (max - min)).round() as u8,
        };
        out.extend_from_slice(&[grey, grey, grey]);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::msgs::types::Header;

    fn raw<'a>(encoding: &str, width: u32, height: u32, step: u32, data: &'a [u8]) -> Image<'a> {
        Image::new(Header::default(), encoding, width, height, step, data)
    }

    #[test]
    fn bgr_and_padding() {
        // 2 x 2 bgr8 with one padding byte per row.
        let data = [1, 2, 3, 4, 5, 6, 0, 7, 8, 9, 10, 11, 12];
        let rgb = image_to_rgb8(&raw("bgr8", 2, 2, 7, &data)).unwrap();
        assert_eq!(rgb.data, [3, 2, 1, 6, 5, 4, 9, 8, 7, 12, 11, 10]);
    }

    #[test]
    fn depth_normalisation() {
        let depth: Vec<u8> = [0u16, 1000, 2000, 1500].iter().flat_map(|v| v.to_le_bytes()).collect();
        let rgb = image_to_rgb8(&raw("16UC1", 4, 1, 8, &depth)).unwrap();
        let grey: Vec<u8> = rgb.data.chunks(3).map(|p| p[0]).collect();
        assert_eq!(grey, [0, 1, 255, 128]);
        let mono: Vec<u8> = [0u16, 65535, 32768].iter().flat_map(|v| v.to_be_bytes()).collect();
        let mut image = raw("mono16", 3, 1, 6, &mono);
        image.is_bigendian = true;
        let grey: Vec<u8> = image_to_rgb8(&image).unwrap().data.chunks(3).map(|p| p[0]).collect();
        assert_eq!(grey, [0, 255, 128]);
    }

    #[test]
    fn jpeg_header_walk() {
        // SOI, APP0 (length 4), fill byte, SOF0 of 640 x 480.
        let data = [
            0xff, 0xd8, 0xff, 0xe0, 0x00, 0x04, 0xaa, 0xbb, 0xff, 0xff, 0xc0, 0x00, 0x11, 0x08, 0x01, 0xe0,
            0x02, 0x80, 0x03,
        ];
        assert_eq!(jpeg_size(&data).unwrap(), (640, 480));
        assert!(matches!(jpeg_size(&data[..15]), Err(Error::Truncated { .. })));
        assert!(matches!(jpeg_size(&[0xff, 0xd8, 0xff, 0xda]), Err(Error::InvalidValue { .. })));
    }
}
