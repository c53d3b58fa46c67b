//! Images to packed RGB8: JPEG/PNG size from the header alone, full or scaled JPEG/PNG decode (1/2, 1/4,
//! 1/8: JPEG in the DCT domain, others through an integer box filter), one rectangle of an image at those
//! scales (a JPEG natively through libjpeg's skip and crop, `jpeg_region.c`), and raw-image conversion
//! (colour, mono and depth encodings). Must not tile or upload images, nor resample by other than those
//! scales.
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

/// The DCT-domain scales JPEG decoders offer, as denominators of the full size (1, 1/2, 1/4, 1/8).
pub const JPEG_SCALE_DENOMINATORS: [u32; 4] = [1, 2, 4, 8];

/// The largest denominator d (1,2,4,8) with ceil(full_width/d) >= wanted_width; 1 when wanted >= full.
pub fn jpeg_scale_for(full_width: u32, wanted_width: u32) -> u32 {
    JPEG_SCALE_DENOMINATORS
        .iter()
        .rev()
        .copied()
        .find(|&denominator| full_width.div_ceil(denominator) >= wanted_width)
        .unwrap_or(1)
}

/// An image decoded at 1/`denominator` of its full size: `ceil(width / denominator)` x
/// `ceil(height / denominator)` px.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ScaledRgb8 {
    pub image: Rgb8Image,
    pub denominator: u32,
    /// What produced the pixels: [`JpegBackend::name`] (JPEG, scaled in the DCT domain), `"image"` (a full
    /// decode by the `image` crate, then [`box_downscale`]) or `"raw"` (a raw image, box-downscaled).
    pub decoder: &'static str,
}

/// A JPEG decoder that scales in the DCT domain.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum JpegBackend {
    /// libjpeg-turbo's TurboJPEG library (native builds only; an error in the browser build).
    LibjpegTurbo,
    /// The pure-Rust `jpeg-decoder` crate (every target; the browser's decoder).
    JpegDecoder,
}

impl JpegBackend {
    pub fn name(self) -> &'static str {
        match self {
            JpegBackend::LibjpegTurbo => "libjpeg-turbo",
            JpegBackend::JpegDecoder => "jpeg-decoder",
        }
    }
}

/// The backends [`decode_rgb8_scaled`] tries, in order, before a full decode by the `image` crate.
const JPEG_BACKENDS: &[JpegBackend] = if cfg!(target_arch = "wasm32") {
    &[JpegBackend::JpegDecoder]
} else {
    &[JpegBackend::LibjpegTurbo, JpegBackend::JpegDecoder]
};

/// Decodes at 1/denominator of full size ("at least wanted_width wide"): JPEG in the DCT domain
/// (libjpeg-turbo natively, the pure-Rust `jpeg-decoder` in wasm); other formats full decode + box filter.
///
/// The denominator is [`jpeg_scale_for`]`(width, wanted_width)`. A JPEG one DCT decoder refuses (CMYK for
/// libjpeg-turbo, a warning such as extraneous bytes, a failed init) goes to the next one, and last to the
/// `image` crate's full decode; the error names every decoder's reason when all refuse.
pub fn decode_rgb8_scaled(image: &CompressedImage<'_>, wanted_width: u32) -> Result<ScaledRgb8> {
    let format = compressed_format(image)?;
    let (width, _) = image_size(image)?;
    let denominator = jpeg_scale_for(width, wanted_width);
    let full_decode = || -> Result<ScaledRgb8> {
        let full = decode_rgb8(image)?;
        Ok(ScaledRgb8 { image: box_downscale(&full, denominator)?, denominator, decoder: "image" })
    };
    if format != CompressedFormat::Jpeg {
        return full_decode();
    }
    let reason = |e: Error| match e {
        Error::ImageDecode { reason, .. } => reason,
        other => other.to_string(),
    };
    let mut reasons = Vec::new();
    for &backend in JPEG_BACKENDS {
        match decode_jpeg_with(backend, image.data, denominator) {
            Ok(scaled) => return Ok(ScaledRgb8 { image: scaled, denominator, decoder: backend.name() }),
            Err(e) => reasons.push(format!("{}: {}", backend.name(), reason(e))),
        }
    }
    full_decode().map_err(|e| {
        reasons.push(format!("image: {}", reason(e)));
        Error::ImageDecode { format: "JPEG".to_owned(), reason: reasons.join("; ") }
    })
}

/// Decodes a JPEG at 1/`denominator` (one of [`JPEG_SCALE_DENOMINATORS`]) of its full size with one
/// backend, to RGB (grey replicated, CMYK converted). Sizes are checked as in [`decode_rgb8`].
pub fn decode_jpeg_with(backend: JpegBackend, data: &[u8], denominator: u32) -> Result<Rgb8Image> {
    if !JPEG_SCALE_DENOMINATORS.contains(&denominator) {
        return Err(Error::InvalidValue {
            what: format!("JPEG scale denominator (one of {JPEG_SCALE_DENOMINATORS:?})"),
            value: denominator.to_string(),
        });
    }
    let (width, height) = jpeg_size(data)?;
    check_size(width, height)?;
    let scaled =
        ScaledSize { width: width.div_ceil(denominator), height: height.div_ceil(denominator), denominator };
    let decoded = match backend {
        JpegBackend::LibjpegTurbo => turbo::decode(data, (width, height), scaled),
        JpegBackend::JpegDecoder => pure::decode(data, (width, height), scaled),
    };
    decoded.map_err(|reason| Error::ImageDecode { format: format!("JPEG ({})", backend.name()), reason })
}

/// A rectangle of an image, px: columns `x..x + width`, rows `y..y + height`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct PixelRect {
    pub x: u32,
    pub y: u32,
    pub width: u32,
    pub height: u32,
}

impl PixelRect {
    /// The pixels of an image `width` x `height` scaled by 1/`denominator` (`ceil` sizes) that cover this
    /// rectangle of the full-size image, clipped to the image; `None` when nothing of it is inside.
    pub fn scaled(&self, width: u32, height: u32, denominator: u32) -> Option<PixelRect> {
        let d = u64::from(denominator.max(1));
        let clip = |start: u32, len: u32, side: u32| {
            let end = (u64::from(start) + u64::from(len)).min(u64::from(side));
            let (first, last) = (u64::from(start) / d, end.div_ceil(d));
            (u64::from(start) < end).then(|| (first as u32, (last - first) as u32))
        };
        let (x, w) = clip(self.x, self.width, width)?;
        let (y, h) = clip(self.y, self.height, height)?;
        Some(PixelRect { x, y, width: w, height: h })
    }
}

/// A rectangle of an image decoded at 1/`denominator` of its full size.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct RegionRgb8 {
    /// The rectangle's pixels, `rect.width` x `rect.height`.
    pub image: Rgb8Image,
    /// Where they lie in the image scaled by 1/`denominator` (`ceil(width / d)` x `ceil(height / d)` px).
    pub rect: PixelRect,
    pub denominator: u32,
    /// `"libjpeg-turbo"` (a JPEG decoded only where the rectangle is) or the decoder of a whole-image
    /// [`decode_rgb8_scaled`] the rectangle was cut from.
    pub decoder: &'static str,
}

/// Decodes the part of `image` that covers `full_rect` (full-size px; clipped to the image) at
/// 1/d, d = [`jpeg_scale_for`]`(width, wanted_width)`.
///
/// A JPEG goes natively through libjpeg-turbo's libjpeg API: rows above the rectangle are skipped (Huffman
/// only), only the iMCU columns holding it are transformed, decoding stops after its last row. So a
/// rectangle in the top half of a 7680 x 3840 panorama costs a fraction of a full decode. Where that refuses
/// (CMYK, other formats, the browser build) the whole image is decoded at 1/d ([`decode_rgb8_scaled`]) and
/// the rectangle cut out of it.
pub fn decode_rgb8_region(
    image: &CompressedImage<'_>,
    wanted_width: u32,
    full_rect: PixelRect,
) -> Result<RegionRgb8> {
    let format = compressed_format(image)?;
    let (width, height) = image_size(image)?;
    let denominator = jpeg_scale_for(width, wanted_width);
    let rect = scaled_region(full_rect, width, height, denominator)?;
    if format == CompressedFormat::Jpeg
        && let Ok(pixels) = region::decode(image.data, denominator, rect)
    {
        return Ok(RegionRgb8 {
            image: pixels,
            rect,
            denominator,
            decoder: JpegBackend::LibjpegTurbo.name(),
        });
    }
    let whole = decode_rgb8_scaled(image, wanted_width)?;
    Ok(RegionRgb8 { image: crop(&whole.image, rect)?, rect, denominator, decoder: whole.decoder })
}

/// [`PixelRect::scaled`] of `full_rect` in a `width` x `height` image at 1/`denominator`, or the error
/// of a rectangle outside the image.
pub fn scaled_region(full_rect: PixelRect, width: u32, height: u32, denominator: u32) -> Result<PixelRect> {
    full_rect.scaled(width, height, denominator).ok_or_else(|| Error::InvalidValue {
        what: format!("image region (inside the {width} x {height} image)"),
        value: format!("{full_rect:?}"),
    })
}

/// The pixels of `rect` (inside `image`).
pub fn crop(image: &Rgb8Image, rect: PixelRect) -> Result<Rgb8Image> {
    let (w, h) = (image.width as usize, image.height as usize);
    let inside = u64::from(rect.x) + u64::from(rect.width) <= w as u64
        && u64::from(rect.y) + u64::from(rect.height) <= h as u64;
    if image.data.len() != w * h * 3 || !inside {
        return Err(Error::InvalidValue {
            what: format!("crop of an RGB8 image of {w} x {h} px ({} bytes)", image.data.len()),
            value: format!("{rect:?}"),
        });
    }
    let (x, width) = (rect.x as usize * 3, rect.width as usize * 3);
    let rows = image.data.chunks_exact(w * 3).skip(rect.y as usize).take(rect.height as usize);
    let data = rows.flat_map(|row| &row[x..x + width]).copied().collect();
    Ok(Rgb8Image { width: rect.width, height: rect.height, data })
}

#[cfg(not(target_arch = "wasm32"))]
mod region {
    use std::ffi::{CStr, c_char, c_int, c_uint, c_ulong};

    use super::{MAX_PIXELS, PixelRect, Rgb8Image};

    unsafe extern "C" {
        /// `src/jpeg_region.c` (compiled by build.rs against libjpeg62-turbo).
        fn hp_jpeg_decode_region(
            data: *const u8,
            len: c_ulong,
            denom: c_uint,
            x: c_uint,
            y: c_uint,
            w: c_uint,
            h: c_uint,
            out: *mut u8,
            out_len: c_ulong,
            out_size: *mut c_uint,
            message: *mut c_char,
            message_len: usize,
        ) -> c_int;
    }

    /// `rect` of the JPEG scaled by 1/`denominator`, through libjpeg (the C side checks it lies inside).
    pub(super) fn decode(data: &[u8], denominator: u32, rect: PixelRect) -> Result<Rgb8Image, String> {
        let pixels = u64::from(rect.width) * u64::from(rect.height);
        if pixels == 0 || pixels > MAX_PIXELS {
            return Err(format!("region of {} x {} px", rect.width, rect.height));
        }
        let mut out = vec![0u8; pixels as usize * 3];
        let mut size = [0 as c_uint; 2];
        let mut message = [0 as c_char; 200];
        // SAFETY: every pointer is valid for the length passed with it; the C side writes at most
        // `out.len()` bytes to `out`, two values to `size` and a NUL-terminated string within `message`,
        // and returns (libjpeg's errors longjmp inside C, never across this call).
        let status = unsafe {
            hp_jpeg_decode_region(
                data.as_ptr(),
                data.len() as c_ulong,
                denominator,
                rect.x,
                rect.y,
                rect.width,
                rect.height,
                out.as_mut_ptr(),
                out.len() as c_ulong,
                size.as_mut_ptr(),
                message.as_mut_ptr(),
                message.len(),
            )
        };
        if status != 0 {
            // SAFETY: the C side NUL-terminates within the buffer (it was zeroed, and strncpy leaves the
            // last byte 0).
            let reason = unsafe { CStr::from_ptr(message.as_ptr()) };
            return Err(reason.to_string_lossy().into_owned());
        }
        Ok(Rgb8Image { width: rect.width, height: rect.height, data: out })
    }
}

#[cfg(target_arch = "wasm32")]
mod region {
    use super::{PixelRect, Rgb8Image};

    pub(super) fn decode(_: &[u8], _: u32, _: PixelRect) -> Result<Rgb8Image, String> {
        Err("libjpeg is not part of the browser build".to_owned())
    }
}

/// The output size of a decode at 1/`denominator`, px.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
struct ScaledSize {
    width: u32,
    height: u32,
    denominator: u32,
}

#[cfg(not(target_arch = "wasm32"))]
mod turbo {
    use super::{Rgb8Image, ScaledSize};

    /// TurboJPEG 2.x (`tjDecompress2`) scales by the largest of its factors (2, 15/8, .., 1/8) whose output
    /// fits the buffer; asked for `ceil(size / d)` that is exactly 1/d (each larger factor gives more pixels).
    pub(super) fn decode(data: &[u8], full: (u32, u32), scaled: ScaledSize) -> Result<Rgb8Image, String> {
        let mut decompressor = turbojpeg::Decompressor::new().map_err(|e| format!("init: {e}"))?;
        let header = decompressor.read_header(data).map_err(|e| e.to_string())?;
        if (header.width, header.height) != (full.0 as usize, full.1 as usize) {
            return Err(format!(
                "header says {} x {} but the SOF marker {} x {}",
                header.width, header.height, full.0, full.1
            ));
        }
        let (width, height) = (scaled.width as usize, scaled.height as usize);
        let mut pixels = vec![0u8; width * height * 3];
        let output = turbojpeg::Image {
            pixels: &mut pixels[..],
            width,
            pitch: width * 3,
            height,
            format: turbojpeg::PixelFormat::RGB,
        };
        decompressor.decompress(data, output).map_err(|e| e.to_string())?;
        Ok(Rgb8Image { width: scaled.width, height: scaled.height, data: pixels })
    }
}

#[cfg(target_arch = "wasm32")]
mod turbo {
    use super::{Rgb8Image, ScaledSize};

    pub(super) fn decode(_: &[u8], _: (u32, u32), _: ScaledSize) -> Result<Rgb8Image, String> {
        Err("libjpeg-turbo is not part of the browser build".to_owned())
    }
}

mod pure {
    use super::{MAX_PIXELS, Rgb8Image, ScaledSize, box_downscale};
    use jpeg_decoder::{Decoder, PixelFormat};

    /// `Decoder::scale` picks the smallest of 1/8, 1/4, 1/2, 1 reaching the request on *either* axis, so only
    /// the longer side is requested. Images under 5 px a side can land on a smaller scale with the same
    /// length along that side; those are decoded in full and box-downscaled.
    pub(super) fn decode(data: &[u8], full: (u32, u32), scaled: ScaledSize) -> Result<Rgb8Image, String> {
        let (width, height) = full;
        let request =
            if width >= height { (scaled.width as u16, u16::MAX) } else { (u16::MAX, scaled.height as u16) };
        let image = decode_at(data, request)?;
        if (image.width, image.height) == (scaled.width, scaled.height) {
            return Ok(image);
        }
        let full_image = decode_at(data, (width as u16, height as u16))?;
        if (full_image.width, full_image.height) != full {
            return Err(format!(
                "decoded {} x {}, the header says {width} x {height}",
                full_image.width, full_image.height
            ));
        }
        box_downscale(&full_image, scaled.denominator).map_err(|e| e.to_string())
    }

    fn decode_at(data: &[u8], request: (u16, u16)) -> Result<Rgb8Image, String> {
        let mut decoder = Decoder::new(data);
        // CMYK, 4 bytes a pixel, is the widest 8-bit output.
        decoder.set_max_decoding_buffer_size(MAX_PIXELS as usize * 4);
        let (width, height) = decoder.scale(request.0, request.1).map_err(|e| e.to_string())?;
        let pixels = decoder.decode().map_err(|e| e.to_string())?;
        let info = decoder.info().ok_or("no image info after decoding")?;
        let (width, height) = (u32::from(width), u32::from(height));
        let count = width as usize * height as usize;
        let bytes = info.pixel_format.pixel_bytes();
        if pixels.len() != count * bytes {
            return Err(format!(
                "{} bytes for {width} x {height} {:?} pixels (expected {})",
                pixels.len(),
                info.pixel_format,
                count * bytes
            ));
        }
        let data = match info.pixel_format {
            PixelFormat::RGB24 => pixels,
            PixelFormat::L8 => pixels.iter().flat_map(|&v| [v, v, v]).collect(),
            // 12- and 16-bit lossless JPEGs, native-endian: the high byte.
            PixelFormat::L16 => pixels
                .chunks_exact(2)
                .flat_map(|p| {
                    let v = (u16::from_ne_bytes([p[0], p[1]]) >> 8) as u8;
                    [v, v, v]
                })
                .collect(),
            // jpeg-decoder undoes Adobe's inversion: 0 is no ink. The naive conversion (no colour management),
            // as `image` 0.24 did with this decoder: channel = (255 - ink) * (255 - k) / 255.
            PixelFormat::CMYK32 => pixels
                .chunks_exact(4)
                .flat_map(|p| {
                    let paper = 255 - u32::from(p[3]);
                    let channel = |ink: u8| (((255 - u32::from(ink)) * paper + 127) / 255) as u8;
                    [channel(p[0]), channel(p[1]), channel(p[2])]
                })
                .collect(),
        };
        Ok(Rgb8Image { width, height, data })
    }
}

/// Averages `denominator` x `denominator` blocks (rounded to nearest; the last row and column of blocks
/// average the pixels they cover): `ceil(width / d)` x `ceil(height / d)` px. Denominator 1 (or 0) copies.
pub fn box_downscale(image: &Rgb8Image, denominator: u32) -> Result<Rgb8Image> {
    let (w, h) = (image.width as usize, image.height as usize);
    if image.data.len() != w * h * 3 {
        return Err(Error::InvalidValue {
            what: format!("RGB8 image data of {w} x {h} px (expected {} bytes)", w * h * 3),
            value: format!("{} bytes", image.data.len()),
        });
    }
    let d = denominator.max(1) as usize;
    if d == 1 {
        return Ok(image.clone());
    }
    let (out_w, out_h) = (w.div_ceil(d), h.div_ceil(d));
    let mut data = Vec::with_capacity(out_w * out_h * 3);
    let mut sums = vec![[0u64; 3]; out_w];
    for out_y in 0..out_h {
        sums.fill([0; 3]);
        let rows = out_y * d..((out_y + 1) * d).min(h);
        let row_count = rows.len();
        for row in image.data[rows.start * w * 3..rows.end * w * 3].chunks_exact(w * 3) {
            for (x, px) in row.chunks_exact(3).enumerate() {
                let sum = &mut sums[x / d];
                sum.iter_mut().zip(px).for_each(|(s, &v)| *s += u64::from(v));
            }
        }
        for (out_x, sum) in sums.iter().enumerate() {
            let count = (row_count * (w - out_x * d).min(d)) as u64;
            data.extend(sum.map(|s| ((s + count / 2) / count) as u8));
        }
    }
    Ok(Rgb8Image { width: out_w as u32, height: out_h as u32, data })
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
    use crate::frames::Panorama;
    use crate::msgs::types::Header;
    use image::ImageEncoder as _;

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

    /// A smooth gradient (red along x, green along y) under a 24 px checkerboard in blue: both the easy
    /// and the hard case for a DCT-domain downscale.
    fn test_pattern(width: u32, height: u32) -> Rgb8Image {
        let mut data = Vec::with_capacity(width as usize * height as usize * 3);
        for y in 0..height {
            for x in 0..width {
                let checker = (x / 24 + y / 24) % 2 == 0;
                data.extend_from_slice(&[
                    (x * 255 / (width - 1)) as u8,
                    (y * 255 / (height - 1)) as u8,
                    if checker { 200 } else { 60 },
                ]);
            }
        }
        Rgb8Image { width, height, data }
    }

    fn encode_jpeg(width: u32, height: u32, pixels: &[u8], colour: image::ExtendedColorType) -> Vec<u8> {
        let mut out = Vec::new();
        image::codecs::jpeg::JpegEncoder::new_with_quality(&mut out, 90)
            .encode(pixels, width, height, colour)
            .unwrap();
        out
    }

    fn compressed<'a>(format: &str, data: &'a [u8]) -> CompressedImage<'a> {
        CompressedImage { header: Header::default(), format: format.to_owned(), data }
    }

    /// Mean |difference| of BT.601 luma, Y = (77 R + 150 G + 29 B) / 256.
    fn luma_mean_abs_diff(a: &Rgb8Image, b: &Rgb8Image) -> f64 {
        assert_eq!((a.width, a.height), (b.width, b.height));
        let luma =
            |p: &[u8]| (77 * i64::from(p[0]) + 150 * i64::from(p[1]) + 29 * i64::from(p[2])) as f64 / 256.0;
        let total: f64 =
            a.data.chunks_exact(3).zip(b.data.chunks_exact(3)).map(|(p, q)| (luma(p) - luma(q)).abs()).sum();
        total / (a.data.len() / 3) as f64
    }

    fn mean_abs_diff(a: &Rgb8Image, b: &Rgb8Image) -> f64 {
        assert_eq!((a.width, a.height), (b.width, b.height));
        let total: u64 = a.data.iter().zip(&b.data).map(|(&x, &y)| u64::from(x.abs_diff(y))).sum();
        total as f64 / a.data.len() as f64
    }

    #[test]
    fn scale_choice_from_panel_width() {
        // Insta360 X4: 5760 x 2880 and 7680 x 3840.
        assert_eq!(jpeg_scale_for(5760, 800), 4); // 1440 >= 800, 720 < 800
        assert_eq!(jpeg_scale_for(5760, 1440), 4);
        assert_eq!(jpeg_scale_for(5760, 1441), 2);
        assert_eq!(jpeg_scale_for(5760, 2880), 2);
        assert_eq!(jpeg_scale_for(5760, 2881), 1);
        assert_eq!(jpeg_scale_for(5760, 5760), 1);
        assert_eq!(jpeg_scale_for(5760, 6000), 1);
        assert_eq!(jpeg_scale_for(7680, 960), 8);
        assert_eq!(jpeg_scale_for(7680, 961), 4);
        assert_eq!(jpeg_scale_for(5760, 0), 8);
        // ceil: 645 / 8 = 80.6 -> 81 px still reaches 81.
        assert_eq!(jpeg_scale_for(645, 81), 8);
        assert_eq!(jpeg_scale_for(645, 82), 4);
        assert_eq!(jpeg_scale_for(1, 1), 8);
        assert_eq!(jpeg_scale_for(0, 1), 1);
    }

    #[test]
    fn box_downscale_exact() {
        // 3 x 2 by 2: a full 2 x 2 block and a 1 x 2 edge column; means rounded to nearest.
        let image = Rgb8Image {
            width: 3,
            height: 2,
            data: vec![0, 10, 255, 1, 10, 255, 7, 7, 7, 0, 10, 255, 2, 11, 254, 9, 8, 7],
        };
        let half = box_downscale(&image, 2).unwrap();
        assert_eq!((half.width, half.height), (2, 1));
        assert_eq!(half.data, [1, 10, 255, 8, 8, 7]);
        assert_eq!(box_downscale(&image, 1).unwrap(), image);
        let one = box_downscale(&image, 8).unwrap();
        assert_eq!((one.width, one.height, one.data.len()), (1, 1, 3));
        let short = Rgb8Image { data: vec![0; 17], ..image };
        assert!(matches!(box_downscale(&short, 2), Err(Error::InvalidValue { .. })));
    }

    /// The pattern at q90 as `image`'s encoder writes it (4:4:4) and, natively, as libjpeg-turbo does with
    /// 4:2:0 chroma (what cameras write).
    fn test_jpegs(pattern: &Rgb8Image) -> Vec<(&'static str, Vec<u8>)> {
        let (width, height) = (pattern.width, pattern.height);
        let mut jpegs =
            vec![("4:4:4", encode_jpeg(width, height, &pattern.data, image::ExtendedColorType::Rgb8))];
        #[cfg(not(target_arch = "wasm32"))]
        {
            let image = turbojpeg::Image {
                pixels: &pattern.data[..],
                width: width as usize,
                pitch: width as usize * 3,
                height: height as usize,
                format: turbojpeg::PixelFormat::RGB,
            };
            jpegs.push((
                "4:2:0",
                turbojpeg::compress(image, 90, turbojpeg::Subsamp::Sub2x2).unwrap().to_vec(),
            ));
        }
        jpegs
    }

    /// Bounds on the mean |difference| (levels of 255) between a DCT-domain decode at 1/d and the full decode
    /// box-downscaled, 1.5x to 2x what was measured on the 645 x 323 pattern (in brackets, over d = 1..8):
    /// - luma, every decoder and sampling: 1.0 (0.01..0.53); between the two decoders: 1.0 (0.02..0.64).
    ///   A wrong scale, a shifted row or swapped channels give tens of levels.
    /// - RGB, libjpeg-turbo: 3.5 (4:4:4 0.01..0.42, 4:2:0 0.16..2.36: its chroma upsampling differs from
    ///   zune-jpeg's in the full decode).
    /// - RGB, jpeg-decoder: 4:4:4 1.5 (0.04..0.85). 4:2:0 by d: 0.5, 4.5, 10, 26 (0.15, 2.8, 6.7, 17.1):
    ///   it decodes 4:2:0 chroma at the luma's scale and upsamples it 2x, so colour is half the output's
    ///   resolution (libjpeg-turbo IDCT-scales chroma to full output resolution); the blue 3 px checker at
    ///   1/8 is the worst case for that.
    fn rgb_bound(backend: JpegBackend, sampling: &str, denominator: u32) -> f64 {
        match (backend, sampling, denominator) {
            (JpegBackend::LibjpegTurbo, _, _) => 3.5,
            (JpegBackend::JpegDecoder, "4:4:4", _) => 1.5,
            (JpegBackend::JpegDecoder, _, 1) => 0.5,
            (JpegBackend::JpegDecoder, _, 2) => 4.5,
            (JpegBackend::JpegDecoder, _, 4) => 10.0,
            (JpegBackend::JpegDecoder, _, _) => 26.0,
        }
    }
    const LUMA_MEAN_ABS: f64 = 1.0;

    #[test]
    fn a_full_size_rectangle_scales_to_the_pixels_covering_it() {
        let rect = |x, y, width, height| PixelRect { x, y, width, height };
        // 645 x 323 at 1/8 is 81 x 41: columns 10..27 lie in scaled columns 1..4, rows 0..8 in row 0.
        assert_eq!(rect(10, 0, 17, 8).scaled(645, 323, 8), Some(rect(1, 0, 3, 1)));
        // Clipped at the right and bottom edges; the last scaled pixel covers the image's end.
        assert_eq!(rect(640, 320, 100, 100).scaled(645, 323, 8), Some(rect(80, 40, 1, 1)));
        assert_eq!(rect(0, 0, 645, 323).scaled(645, 323, 1), Some(rect(0, 0, 645, 323)));
        assert_eq!(rect(645, 0, 10, 10).scaled(645, 323, 2), None);
        assert_eq!(rect(5, 5, 0, 10).scaled(645, 323, 2), None);
        assert_eq!(rect(u32::MAX, 0, u32::MAX, 1).scaled(645, 323, 1), None);
    }

    #[test]
    fn a_region_decode_is_the_same_rectangle_of_the_whole_decode() {
        let pattern = test_pattern(645, 323);
        let rect = |x, y, width, height| PixelRect { x, y, width, height };
        // Unaligned to the 8 / 16 px iMCU, at the corners, across the middle, the whole image.
        let rects =
            [rect(0, 0, 37, 21), rect(100, 50, 333, 117), rect(600, 290, 200, 200), rect(0, 0, 645, 323)];
        for (sampling, jpeg) in test_jpegs(&pattern) {
            let image = compressed("jpeg", &jpeg);
            for denominator in JPEG_SCALE_DENOMINATORS {
                let whole =
                    decode_rgb8_scaled(&image, 645usize.div_ceil(denominator as usize) as u32).unwrap();
                assert_eq!(whole.denominator, denominator);
                for full_rect in rects {
                    let case = format!("{sampling} 1/{denominator} {full_rect:?}");
                    let region = decode_rgb8_region(&image, whole.image.width, full_rect).unwrap();
                    let expected = full_rect.scaled(645, 323, denominator).unwrap();
                    assert_eq!((region.rect, region.denominator), (expected, denominator), "{case}");
                    if cfg!(not(target_arch = "wasm32")) {
                        assert_eq!(region.decoder, "libjpeg-turbo", "{case}");
                    }
                    let cut = crop(&whole.image, expected).unwrap();
                    assert_eq!((region.image.width, region.image.height), (cut.width, cut.height), "{case}");
                    let worst = region.image.data.iter().zip(&cut.data).map(|(a, b)| a.abs_diff(*b)).max();
                    assert_eq!(worst, Some(0), "{case}: largest difference from the whole decode");
                }
            }
        }
    }

    #[test]
    fn a_region_outside_the_image_or_of_broken_data_is_an_error() {
        let pattern = test_pattern(64, 32);
        let jpeg = encode_jpeg(64, 32, &pattern.data, image::ExtendedColorType::Rgb8);
        let outside = PixelRect { x: 64, y: 0, width: 8, height: 8 };
        let err = decode_rgb8_region(&compressed("jpeg", &jpeg), 64, outside).unwrap_err();
        assert!(matches!(err, Error::InvalidValue { .. }), "{err}");
        let inside = PixelRect { x: 0, y: 0, width: 64, height: 32 };
        for cut in [jpeg.len() / 2, 200, 4] {
            let result = decode_rgb8_region(&compressed("jpeg", &jpeg[..cut]), 64, inside);
            assert!(result.is_err(), "truncated to {cut} bytes: {result:?}");
        }
        assert_eq!(crop(&pattern, PixelRect { x: 60, y: 0, width: 8, height: 1 }).ok(), None);
    }

    #[test]
    fn scaled_jpeg_matches_box_downscaled_full_decode() {
        let (width, height) = (645, 323);
        let pattern = test_pattern(width, height);
        for (sampling, jpeg) in test_jpegs(&pattern) {
            let full = decode_rgb8(&compressed("jpeg", &jpeg)).unwrap();
            for denominator in JPEG_SCALE_DENOMINATORS {
                let case = format!("{sampling} 1/{denominator}");
                let expected_size = (width.div_ceil(denominator), height.div_ceil(denominator));
                let reference = box_downscale(&full, denominator).unwrap();
                let mut decoded = Vec::new();
                for backend in JPEG_BACKENDS.iter().copied() {
                    let image = decode_jpeg_with(backend, &jpeg, denominator).unwrap();
                    assert_eq!((image.width, image.height), expected_size, "{backend:?} {case}");
                    assert_eq!(image.data.len(), image.width as usize * image.height as usize * 3);
                    let luma = luma_mean_abs_diff(&image, &reference);
                    assert!(luma <= LUMA_MEAN_ABS, "{backend:?} {case}: luma mean |diff| {luma}");
                    let rgb = mean_abs_diff(&image, &reference);
                    let bound = rgb_bound(backend, sampling, denominator);
                    assert!(rgb <= bound, "{backend:?} {case}: RGB mean |diff| {rgb} > {bound}");
                    decoded.push(image);
                }
                for other in &decoded[1..] {
                    let luma = luma_mean_abs_diff(&decoded[0], other);
                    assert!(luma <= LUMA_MEAN_ABS, "{case}: the decoders' luma differs by {luma}");
                }
            }
        }
    }

    #[test]
    fn scaled_decode_picks_the_scale_and_the_decoder() {
        let (width, height) = (645, 323);
        let jpeg =
            encode_jpeg(width, height, &test_pattern(width, height).data, image::ExtendedColorType::Rgb8);
        let expected_decoder = if cfg!(target_arch = "wasm32") { "jpeg-decoder" } else { "libjpeg-turbo" };
        for (wanted, denominator, size) in [
            (0, 8, (81, 41)),
            (81, 8, (81, 41)),
            (82, 4, (162, 81)),
            (323, 2, (323, 162)),
            (400, 1, (645, 323)),
        ] {
            let scaled = decode_rgb8_scaled(&compressed("jpeg", &jpeg), wanted).unwrap();
            assert_eq!(scaled.denominator, denominator, "wanted {wanted}");
            assert_eq!((scaled.image.width, scaled.image.height), size, "wanted {wanted}");
            assert_eq!(scaled.decoder, expected_decoder);
        }
        let pano = Panorama::Compressed { format: "jpeg".into(), data: jpeg.clone(), width, height };
        let from_pano = pano.to_rgb8_scaled(100).unwrap();
        assert_eq!((from_pano.denominator, from_pano.image.width, from_pano.image.height), (4, 162, 81));
        let raw = Panorama::Raw(test_pattern(width, height)).to_rgb8_scaled(100).unwrap();
        assert_eq!((raw.denominator, raw.decoder), (4, "raw"));
        assert_eq!(raw.image, box_downscale(&test_pattern(width, height), 4).unwrap());
    }

    /// jpeg-decoder's scale choice looks at either axis; under 5 px a side it can pick a finer scale, which
    /// the decode corrects (full decode + box filter), so every size stays ceil(side / d).
    #[test]
    fn tiny_jpegs_keep_the_scaled_size() {
        for (width, height) in [(1, 1), (3, 2), (4, 4), (2, 9), (9, 2), (5, 3), (17, 1)] {
            let jpeg = encode_jpeg(
                width,
                height,
                &test_pattern(width.max(2), height.max(2)).data[..(width * height * 3) as usize],
                image::ExtendedColorType::Rgb8,
            );
            for backend in JPEG_BACKENDS.iter().copied() {
                for denominator in JPEG_SCALE_DENOMINATORS {
                    let image = decode_jpeg_with(backend, &jpeg, denominator).unwrap();
                    let expected = (width.div_ceil(denominator), height.div_ceil(denominator));
                    assert_eq!(
                        (image.width, image.height),
                        expected,
                        "{backend:?} {width} x {height} 1/{denominator}"
                    );
                    assert_eq!(image.data.len(), (expected.0 * expected.1 * 3) as usize);
                }
            }
        }
    }

    #[test]
    fn grey_jpeg_scales_to_rgb() {
        let (width, height) = (100, 60);
        let grey: Vec<u8> = (0..width * height).map(|i| (i % width * 255 / (width - 1)) as u8).collect();
        let jpeg = encode_jpeg(width, height, &grey, image::ExtendedColorType::L8);
        for backend in JPEG_BACKENDS.iter().copied() {
            let image = decode_jpeg_with(backend, &jpeg, 4).unwrap();
            assert_eq!((image.width, image.height), (25, 15), "{backend:?}");
            assert!(image.data.chunks_exact(3).all(|p| p[0] == p[1] && p[1] == p[2]), "{backend:?}");
            // Left to right dark to bright, as the gradient.
            let row = &image.data[..25 * 3];
            assert!(row[0] < 30 && row[24 * 3] > 225, "{backend:?}: {} .. {}", row[0], row[24 * 3]);
        }
    }

    /// libjpeg-turbo decodes CMYK only to CMYK, so the scaled path falls back to jpeg-decoder. The JPEG
    /// is written by libjpeg-turbo from Adobe-style (inverted, 255 = no ink) CMYK: red, then white.
    #[cfg(not(target_arch = "wasm32"))]
    #[test]
    fn cmyk_jpeg_falls_back_and_converts() {
        let (width, height) = (32usize, 16usize);
        let pixels: Vec<u8> = (0..width * height)
            .flat_map(|i| if i % width < width / 2 { [255, 0, 0, 255] } else { [255, 255, 255, 255] })
            .collect();
        let image = turbojpeg::Image {
            pixels: &pixels[..],
            width,
            pitch: width * 4,
            height,
            format: turbojpeg::PixelFormat::CMYK,
        };
        let jpeg = turbojpeg::compress(image, 95, turbojpeg::Subsamp::None).unwrap().to_vec();
        assert!(decode_jpeg_with(JpegBackend::LibjpegTurbo, &jpeg, 2).is_err());
        let scaled = decode_rgb8_scaled(&compressed("jpeg", &jpeg), 16).unwrap();
        assert_eq!((scaled.decoder, scaled.image.width, scaled.image.height), ("jpeg-decoder", 16, 8));
        let near = |p: &[u8], rgb: [u8; 3]| p.iter().zip(rgb).all(|(&a, b)| a.abs_diff(b) <= 8);
        let row = &scaled.image.data[4 * 16 * 3..5 * 16 * 3];
        assert!(near(&row[..3], [255, 0, 0]), "{:?}", &row[..3]);
        assert!(near(&row[15 * 3..], [255, 255, 255]), "{:?}", &row[15 * 3..]);
    }

    #[test]
    fn corrupt_jpeg_is_an_error() {
        let (width, height) = (64, 48);
        let jpeg =
            encode_jpeg(width, height, &test_pattern(width, height).data, image::ExtendedColorType::Rgb8);
        let header_only = &jpeg[..jpeg.len() / 8];
        let half = &jpeg[..jpeg.len() / 2];
        let mut garbage = jpeg[..200.min(jpeg.len())].to_vec();
        garbage.extend((0..4000u32).map(|i| (i.wrapping_mul(2_654_435_761) >> 13) as u8));
        for bytes in [header_only, half, &garbage[..], &[0xff, 0xd8][..], &[0xff, 0xd8, 0xff, 0xd9][..]] {
            for backend in JPEG_BACKENDS.iter().copied() {
                for denominator in JPEG_SCALE_DENOMINATORS {
                    assert!(
                        decode_jpeg_with(backend, bytes, denominator).is_err(),
                        "{backend:?} {}",
                        bytes.len()
                    );
                }
            }
        }
        // Whole-image errors name each decoder's reason.
        let Err(Error::ImageDecode { reason, .. }) = decode_rgb8_scaled(&compressed("jpeg", &garbage), 10)
        else {
            panic!("garbage scan data decoded")
        };
        assert!(reason.starts_with("libjpeg-turbo: ") || cfg!(target_arch = "wasm32"), "{reason}");
        assert!(reason.contains("; jpeg-decoder: ") && reason.contains("; image: "), "{reason}");
        assert!(decode_rgb8_scaled(&compressed("jpeg", header_only), 10).is_err());
        assert!(decode_rgb8_scaled(&compressed("jpeg", &[0xff, 0xd8, 0xff, 0xd9]), 10).is_err());
        // Cut inside the scan, both DCT decoders refuse it; zune-jpeg (`decode_rgb8`, as before scaled
        // decoding) pads the missing rows, and the scaled decode falls back to it, saying so.
        assert!(decode_rgb8(&compressed("jpeg", half)).is_ok());
        assert_eq!(decode_rgb8_scaled(&compressed("jpeg", half), 10).unwrap().decoder, "image");
        assert!(matches!(
            decode_jpeg_with(JpegBackend::JpegDecoder, &jpeg, 3),
            Err(Error::InvalidValue { .. })
        ));
    }

    #[test]
    fn absurd_jpeg_size_is_refused_before_decoding() {
        // SOI, then SOF0 of 60000 x 60000 (over MAX_SIDE), nothing else.
        let data = [0xff, 0xd8, 0xff, 0xc0, 0x00, 0x11, 0x08, 0xea, 0x60, 0xea, 0x60, 0x03];
        let refused =
            |r: Result<_>| matches!(r, Err(Error::InvalidValue { what, .. }) if what.contains("image size"));
        assert!(refused(decode_rgb8_scaled(&compressed("jpeg", &data), 800).map(|_| ())));
        for backend in JPEG_BACKENDS.iter().copied() {
            assert!(refused(decode_jpeg_with(backend, &data, 8).map(|_| ())));
        }
    }

    #[test]
    fn png_scales_through_the_box_filter() {
        let (width, height) = (101, 50);
        let pattern = test_pattern(width, height);
        let mut png = Vec::new();
        image::codecs::png::PngEncoder::new(&mut png)
            .write_image(&pattern.data, width, height, image::ExtendedColorType::Rgb8)
            .unwrap();
        let scaled = decode_rgb8_scaled(&compressed("png", &png), 27).unwrap();
        assert_eq!((scaled.denominator, scaled.decoder), (2, "image"));
        assert_eq!((scaled.image.width, scaled.image.height), (51, 25));
        assert_eq!(scaled.image, box_downscale(&pattern, 2).unwrap());
        let full = decode_rgb8_scaled(&compressed("png", &png), 1000).unwrap();
        assert_eq!((full.denominator, full.image), (1, pattern));
    }
}
