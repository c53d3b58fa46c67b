//! The image helpers on bad input: compressed garbage, absurd sizes, raw encodings and steps.
//! Must not test message decoding.

use recording::Error;
use recording::image_decode::{self, MAX_SIDE, Rgb8Image};
use recording::msgs::{CompressedImage, Image};
use std::io::Cursor;

use super::{garbage, header};

fn encode(width: u32, height: u32, rgb: &[u8], format: image::ImageFormat) -> Vec<u8> {
    let buffer = image::RgbImage::from_raw(width, height, rgb.to_vec()).unwrap();
    let mut out = Cursor::new(Vec::new());
    buffer.write_to(&mut out, format).unwrap();
    out.into_inner()
}

fn compressed<'a>(format: &str, data: &'a [u8]) -> CompressedImage<'a> {
    CompressedImage { header: header("pano"), format: format.into(), data }
}

#[test]
fn png_size_and_exact_decode() {
    let rgb: Vec<u8> = (0..18).map(|v| v * 13).collect();
    let png = encode(3, 2, &rgb, image::ImageFormat::Png);
    let image = compressed("png", &png);
    assert_eq!(image_decode::image_size(&image).unwrap(), (3, 2));
    assert_eq!(image_decode::decode_rgb8(&image).unwrap(), Rgb8Image { width: 3, height: 2, data: rgb });
}

#[test]
fn jpeg_size_and_decode() {
    let rgb: Vec<u8> = [200u8, 100, 50].repeat(32 * 16);
    let jpeg = encode(32, 16, &rgb, image::ImageFormat::Jpeg);
    // The ROS format string style does not matter: the bytes are sniffed.
    let image = compressed("rgb8; jpeg compressed bgr8", &jpeg);
    assert_eq!(image_decode::image_size(&image).unwrap(), (32, 16));
    let decoded = image_decode::decode_rgb8(&image).unwrap();
    assert_eq!((decoded.width, decoded.height, decoded.data.len()), (32, 16, 32 * 16 * 3));
    let worst = decoded.data.iter().zip(&rgb).map(|(a, b)| a.abs_diff(*b)).max().unwrap();
    assert!(worst <= 8, "flat colour through JPEG off by {worst}");

    // Header intact, entropy-coded data cut off.
    let cut = compressed("jpeg", &jpeg[..jpeg.len() / 2]);
    assert_eq!(image_decode::image_size(&cut).unwrap(), (32, 16));
    let result = image_decode::decode_rgb8(&cut);
    assert!(matches!(result, Err(Error::ImageDecode { .. }) | Ok(_)), "{result:?}");
}

#[test]
fn compressed_garbage_is_typed() {
    let png = encode(3, 2, &[9; 18], image::ImageFormat::Png);
    assert!(matches!(image_decode::image_size(&compressed("png", &png[..18])), Err(Error::Truncated { .. })));
    assert!(matches!(image_decode::image_size(&compressed("png", &[])), Err(Error::Truncated { .. })));
    let noise = garbage(1, 64);
    assert!(matches!(image_decode::image_size(&compressed("jpeg", &noise)), Err(Error::InvalidValue { .. })));
    assert!(matches!(
        image_decode::decode_rgb8(&compressed("tiff", &noise)),
        Err(Error::UnsupportedEncoding { encoding }) if encoding == "tiff"
    ));
    // A PNG whose pixel data is garbage.
    let mut broken = png.clone();
    let len = broken.len();
    broken[33..len - 12].iter_mut().for_each(|b| *b = 0x5a);
    assert!(matches!(image_decode::decode_rgb8(&compressed("png", &broken)), Err(Error::ImageDecode { .. })));
    for seed in 0..500 {
        let mut bytes = if seed % 2 == 0 { png.clone() } else { vec![0xff, 0xd8] };
        bytes.extend(garbage(seed, (seed % 200) as usize));
        let _ = image_decode::decode_rgb8(&compressed("", &bytes));
    }
}

#[test]
fn absurd_dimensions_are_refused_before_allocating() {
    // JPEG SOF0 claiming 40000 x 8.
    let jpeg = [0xff, 0xd8, 0xff, 0xc0, 0x00, 0x11, 0x08, 0x00, 0x08, 0x9c, 0x40, 0x03];
    assert!(matches!(image_decode::decode_rgb8(&compressed("jpeg", &jpeg)), Err(Error::InvalidValue { .. })));
    // PNG IHDR claiming 20000 x 20000 (each side fine, too many pixels).
    let mut png = vec![0x89, b'P', b'N', b'G', 0x0d, 0x0a, 0x1a, 0x0a, 0, 0, 0, 13];
    png.extend(b"IHDR");
    png.extend(20_000u32.to_be_bytes());
    png.extend(20_000u32.to_be_bytes());
    png.extend([8, 2, 0, 0, 0, 0, 0, 0, 0]);
    assert!(matches!(image_decode::image_size(&compressed("png", &png)), Err(Error::InvalidValue { .. })));

    let raw = Image {
        header: header("pano"),
        height: 1,
        width: MAX_SIDE + 1,
        encoding: "mono8".into(),
        is_bigendian: false,
        step: MAX_SIDE + 1,
        data: &[],
    };
    assert!(matches!(image_decode::image_to_rgb8(&raw), Err(Error::InvalidValue { .. })));
}

fn raw<'a>(encoding: &str, width: u32, height: u32, step: u32, data: &'a [u8]) -> Image<'a> {
    Image::new(header("pano"), encoding, width, height, step, data)
}

#[test]
fn raw_encodings_exact() {
    let rgba = [1, 2, 3, 255, 4, 5, 6, 0];
    assert_eq!(image_decode::image_to_rgb8(&raw("rgba8", 2, 1, 8, &rgba)).unwrap().data, [1, 2, 3, 4, 5, 6]);
    assert_eq!(image_decode::image_to_rgb8(&raw("bgra8", 2, 1, 8, &rgba)).unwrap().data, [3, 2, 1, 6, 5, 4]);
    assert_eq!(image_decode::image_to_rgb8(&raw("rgb8", 1, 1, 3, &[9, 8, 7])).unwrap().data, [9, 8, 7]);
    assert_eq!(
        image_decode::image_to_rgb8(&raw("mono8", 2, 1, 2, &[0, 200])).unwrap().data,
        [0, 0, 0, 200, 200, 200]
    );
    // 32FC1 depth: NaN and 0 are invalid (0), 1 m -> 1, 3 m -> 255, 2 m -> 128.
    let depth: Vec<u8> = [f32::NAN, 1.0, 3.0, 2.0, 0.0].iter().flat_map(|v| v.to_le_bytes()).collect();
    let grey: Vec<u8> = image_decode::image_to_rgb8(&raw("32FC1", 5, 1, 20, &depth))
        .unwrap()
        .data
        .chunks(3)
        .map(|p| p[0])
        .collect();
    assert_eq!(grey, [0, 1, 255, 128, 0]);
}

#[test]
fn raw_bad_step_size_and_encoding() {
    let data = [0u8; 12];
    assert!(matches!(
        image_decode::image_to_rgb8(&raw("rgb8", 2, 2, 5, &data)),
        Err(Error::InvalidValue { .. })
    ));
    assert!(matches!(
        image_decode::image_to_rgb8(&raw("rgb8", 2, 3, 6, &data)),
        Err(Error::Truncated { needed: 18, len: 12, .. })
    ));
    assert!(matches!(
        image_decode::image_to_rgb8(&raw("yuv422", 2, 2, 4, &data)),
        Err(Error::UnsupportedEncoding { encoding }) if encoding == "yuv422"
    ));
    assert!(matches!(
        image_decode::image_to_rgb8(&raw("mono16", 0, 2, 0, &data)),
        Err(Error::InvalidValue { .. })
    ));
}
