//! Reading text and images, and writing files atomically.
//!
//! Every writer goes through [`write_atomic`]: the bytes go to a temporary file in the
//! same directory, which is then renamed over the target, so a crash never leaves a
//! partial file behind.

use crate::error::{DataError, Result};
use crate::image::{DepthImage, GrayImage, RgbImage};
use std::io::{Cursor, Write};
use std::path::Path;

/// Largest image side accepted from outside data, to refuse absurd headers before
/// allocating for them.
pub const MAX_IMAGE_SIDE: u32 = 16_384;

/// Reads a whole file.
pub fn read_bytes(path: &Path) -> Result<Vec<u8>> {
    std::fs::read(path).map_err(|e| DataError::io(path, e))
}

/// Reads a text file, with a line-numbered error if it is not UTF-8.
pub fn read_text(path: &Path) -> Result<String> {
    let bytes = read_bytes(path)?;
    text_from_bytes(path, bytes)
}

/// Checks bytes are UTF-8, naming the line of the first bad byte otherwise.
pub fn text_from_bytes(path: &Path, bytes: Vec<u8>) -> Result<String> {
    String::from_utf8(bytes).map_err(|e| {
        let offset = e.utf8_error().valid_up_to();
        let line = 1 + e.as_bytes()[..offset].iter().filter(|&&b| b == b'\n').count();
        DataError::NotText { path: path.to_path_buf(), line, offset }
    })
}

/// Writes `bytes` to `path` atomically (temporary file in the same folder + rename).
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    let dir = path.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(Path::new("."));
    let name = path
        .file_name()
        .ok_or_else(|| DataError::invalid("path", format!("{} has no file name", path.display())))?;
    let tmp = dir.join(format!(".{}.tmp{}", name.to_string_lossy(), std::process::id()));
    let res = (|| {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
        std::fs::rename(&tmp, path)
    })();
    res.map_err(|e| {
        let _ = std::fs::remove_file(&tmp);
        DataError::io(path, e)
    })
}

fn image_err(path: &Path, e: impl std::fmt::Display) -> DataError {
    DataError::Image { path: path.to_path_buf(), msg: e.to_string() }
}

fn decode_png(path: &Path) -> Result<image::DynamicImage> {
    let bytes = read_bytes(path)?;
    decode_png_bytes(path, &bytes)
}

/// Runs a third-party decoder so that a panic inside it (a decoder bug met by a damaged
/// file, as fuzzing found in `tiff` 0.10) becomes an error naming the file instead of
/// taking down a loader thread or a request.
fn guarded<T>(path: &Path, what: &str, f: impl FnOnce() -> Result<T>) -> Result<T> {
    std::panic::catch_unwind(std::panic::AssertUnwindSafe(f)).unwrap_or_else(|p| {
        let msg = p
            .downcast_ref::<&str>()
            .map(|s| s.to_string())
            .or_else(|| p.downcast_ref::<String>().cloned())
            .unwrap_or_default();
        Err(image_err(path, format!("the {what} decoder failed on this file: {msg}")))
    })
}

/// Decodes PNG bytes (the path is only for messages).
pub fn decode_png_bytes(path: &Path, bytes: &[u8]) -> Result<image::DynamicImage> {
    guarded(path, "PNG", || decode_png_unguarded(path, bytes))
}

fn decode_png_unguarded(path: &Path, bytes: &[u8]) -> Result<image::DynamicImage> {
    let mut reader = image::ImageReader::with_format(Cursor::new(bytes), image::ImageFormat::Png);
    let mut limits = image::Limits::default();
    limits.max_image_width = Some(MAX_IMAGE_SIDE);
    limits.max_image_height = Some(MAX_IMAGE_SIDE);
    reader.limits(limits);
    reader.decode().map_err(|e| image_err(path, format!("cannot decode PNG: {e}")))
}

/// Decodes a PNG as 8-bit RGB (RGB, RGBA, grey or grey + alpha, 8 or 16 bits: see
/// [`rgb_from_dynamic`]).
pub fn rgb_png_from_bytes(path: &Path, bytes: &[u8]) -> Result<RgbImage> {
    rgb_from_dynamic(path, decode_png_bytes(path, bytes)?)
}

/// Image container kinds recognised by their first bytes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ImageKind {
    /// PNG.
    Png,
    /// TIFF (either byte order).
    Tiff,
    /// JPEG (baseline or progressive; RGB only).
    Jpeg,
}

const JPEG_MAGIC: &[u8] = b"\xFF\xD8\xFF";

fn jpeg_reader(bytes: &[u8]) -> image::ImageReader<Cursor<&[u8]>> {
    let mut reader = image::ImageReader::with_format(Cursor::new(bytes), image::ImageFormat::Jpeg);
    let mut limits = image::Limits::default();
    limits.max_image_width = Some(MAX_IMAGE_SIDE);
    limits.max_image_height = Some(MAX_IMAGE_SIDE);
    reader.limits(limits);
    reader
}

/// Decodes 8-bit RGB from PNG or JPEG bytes, told apart by their first bytes (whatever
/// the file's name says).
pub fn rgb_from_bytes(path: &Path, bytes: &[u8]) -> Result<RgbImage> {
    if bytes.starts_with(JPEG_MAGIC) {
        let img = guarded(path, "JPEG", || {
            jpeg_reader(bytes).decode().map_err(|e| image_err(path, format!("cannot decode JPEG: {e}")))
        })?;
        return rgb_from_dynamic(path, img);
    }
    if !bytes.starts_with(b"\x89PNG") {
        return Err(image_err(path, "an RGB image must be a PNG or a JPEG (unknown first bytes)"));
    }
    rgb_png_from_bytes(path, bytes)
}

/// Loads an 8-bit RGB image, PNG or JPEG (see [`rgb_from_bytes`]; RGBA, grey, grey + alpha
/// and 16-bit PNGs are converted by [`rgb_from_dynamic`]).
pub fn load_rgb(path: &Path) -> Result<RgbImage> {
    rgb_from_bytes(path, &read_bytes(path)?)
}

/// Encodes RGB as a baseline JPEG of `quality` (1..=100).
pub fn encode_rgb_jpeg(img: &RgbImage, quality: u8) -> Result<Vec<u8>> {
    let mut out = Vec::new();
    image::codecs::jpeg::JpegEncoder::new_with_quality(&mut out, quality.clamp(1, 100))
        .encode(&img.data, img.width as u32, img.height as u32, image::ExtendedColorType::Rgb8)
        .map_err(|e| image_err(Path::new("jpeg"), e))?;
    Ok(out)
}

/// The kind and pixel size of PNG, TIFF or JPEG bytes, read from the header without decoding
/// the pixels (so a size limit can be checked before any large allocation).
pub fn image_header(path: &Path, bytes: &[u8]) -> Result<(ImageKind, u32, u32)> {
    if bytes.starts_with(b"\x89PNG\r\n\x1a\n") {
        if bytes.len() < 24 || &bytes[12..16] != b"IHDR" {
            return Err(image_err(path, "truncated PNG header"));
        }
        let w = u32::from_be_bytes(bytes[16..20].try_into().expect("4 bytes"));
        let h = u32::from_be_bytes(bytes[20..24].try_into().expect("4 bytes"));
        return Ok((ImageKind::Png, w, h));
    }
    if bytes.starts_with(b"II*\0") || bytes.starts_with(b"MM\0*") {
        return guarded(path, "TIFF", || {
            let mut dec = tiff::decoder::Decoder::new(Cursor::new(bytes))
                .map_err(|e| image_err(path, format!("cannot read TIFF: {e}")))?;
            let (w, h) = dec.dimensions().map_err(|e| image_err(path, format!("cannot read TIFF: {e}")))?;
            Ok((ImageKind::Tiff, w, h))
        });
    }
    if bytes.starts_with(JPEG_MAGIC) {
        return guarded(path, "JPEG", || {
            let (w, h) = jpeg_reader(bytes)
                .into_dimensions()
                .map_err(|e| image_err(path, format!("cannot read JPEG header: {e}")))?;
            Ok((ImageKind::Jpeg, w, h))
        });
    }
    Err(image_err(path, "neither a PNG, a TIFF nor a JPEG image (unknown first bytes)"))
}

/// Converts a decoded image to 8-bit RGB: RGB, RGBA, grey or grey + alpha, 8 or 16 bits per
/// sample. 16-bit samples are rounded to the nearest 8-bit value, round(v / 257) (so 65535 →
/// 255, 257·k → k; `image`'s conversion, `(v + 128) / 257`), alpha is dropped (not composited),
/// and grey is copied into R, G and B. Float images are refused.
pub fn rgb_from_dynamic(path: &Path, img: image::DynamicImage) -> Result<RgbImage> {
    use image::DynamicImage as D;
    let rgb = match img {
        D::ImageRgb8(i) => i,
        D::ImageRgba8(_)
        | D::ImageLuma8(_)
        | D::ImageLumaA8(_)
        | D::ImageRgb16(_)
        | D::ImageRgba16(_)
        | D::ImageLuma16(_)
        | D::ImageLumaA16(_) => img.to_rgb8(),
        other => {
            return Err(image_err(
                path,
                format!(
                    "expected an 8- or 16-bit RGB, RGBA, grey or grey + alpha image, found {:?}",
                    other.color()
                ),
            ))
        }
    };
    let (w, h) = rgb.dimensions();
    Ok(RgbImage::from_raw(w as usize, h as usize, rgb.into_raw()))
}

/// Loads an 8-bit grey PNG (a mask).
pub fn load_gray_png(path: &Path) -> Result<GrayImage> {
    let img = decode_png(path)?;
    let g = img.to_luma8();
    let (w, h) = g.dimensions();
    Ok(GrayImage::from_raw(w as usize, h as usize, g.into_raw()))
}

/// Loads a 16-bit grey PNG of depth in millimetres (scaled by `scale` to metres; 0 is
/// a hole, kept as NaN).
pub fn load_depth_png_mm(path: &Path, scale: f32) -> Result<DepthImage> {
    let bytes = read_bytes(path)?;
    depth_png_from_bytes(path, &bytes, scale)
}

/// Decodes a 16-bit depth PNG from bytes (see [`load_depth_png_mm`]).
pub fn depth_png_from_bytes(path: &Path, bytes: &[u8], scale: f32) -> Result<DepthImage> {
    let img = decode_png_bytes(path, bytes)?;
    let g = match img {
        image::DynamicImage::ImageLuma16(g) => g,
        other => {
            return Err(image_err(
                path,
                format!("expected a 16-bit grey depth PNG, found {:?}", other.color()),
            ))
        }
    };
    let (w, h) = g.dimensions();
    let data = g.into_raw().into_iter().map(|v| if v == 0 { f32::NAN } else { v as f32 * scale }).collect();
    Ok(DepthImage::from_raw(w as usize, h as usize, data))
}

/// Loads a single-channel floating-point TIFF of depth in metres (any compression the
/// `tiff` crate reads, LZW included). Values ≤ 0 (Cornell's missing points, Jacquard
/// stereo's −1) and non-finite values become NaN holes.
pub fn load_depth_tiff(path: &Path) -> Result<DepthImage> {
    let bytes = read_bytes(path)?;
    depth_tiff_from_bytes(path, &bytes)
}

/// Decodes a depth TIFF from bytes (see [`load_depth_tiff`]).
pub fn depth_tiff_from_bytes(path: &Path, bytes: &[u8]) -> Result<DepthImage> {
    guarded(path, "TIFF", || depth_tiff_unguarded(path, bytes))
}

fn depth_tiff_unguarded(path: &Path, bytes: &[u8]) -> Result<DepthImage> {
    use tiff::decoder::{Decoder, DecodingResult, Limits};
    let mut dec = Decoder::new(Cursor::new(bytes))
        .map_err(|e| image_err(path, format!("cannot read TIFF: {e}")))?
        .with_limits(Limits::default());
    let (w, h) = dec.dimensions().map_err(|e| image_err(path, format!("cannot read TIFF: {e}")))?;
    if w == 0 || h == 0 || w > MAX_IMAGE_SIDE || h > MAX_IMAGE_SIDE {
        return Err(image_err(path, format!("TIFF of {w}×{h} pixels is outside 1..={MAX_IMAGE_SIDE}")));
    }
    let ct = dec.colortype().map_err(|e| image_err(path, format!("cannot read TIFF: {e}")))?;
    let img = dec.read_image().map_err(|e| image_err(path, format!("cannot decode TIFF: {e}")))?;
    let data: Vec<f32> = match img {
        DecodingResult::F32(v) => v,
        DecodingResult::F64(v) => v.into_iter().map(|x| x as f32).collect(),
        _ => return Err(image_err(path, format!("expected a float32 depth TIFF in metres, found {ct:?}"))),
    };
    if data.len() != (w as usize) * (h as usize) {
        return Err(image_err(
            path,
            format!("expected one channel of {w}×{h}, found {} values ({ct:?})", data.len()),
        ));
    }
    let data = data.into_iter().map(|v| if v.is_finite() && v > 0.0 { v } else { f32::NAN }).collect();
    Ok(DepthImage::from_raw(w as usize, h as usize, data))
}

/// Refuses a depth image without one valid pixel (every value a hole: 0 in a PNG,
/// ≤ 0, NaN or infinite in a TIFF, no point in a point cloud).
pub fn check_some_depth(path: &Path, d: &DepthImage) -> Result<()> {
    if d.range().is_none() {
        return Err(image_err(
            path,
            format!(
                "no valid depth pixel: all {}×{} values are holes (0, ≤ 0, NaN or infinite)",
                d.width, d.height
            ),
        ));
    }
    Ok(())
}

/// Encodes an RGB image as PNG bytes.
pub fn encode_rgb_png(img: &RgbImage) -> Result<Vec<u8>> {
    encode_png(&img.data, img.width, img.height, image::ExtendedColorType::Rgb8)
}

/// Encodes a grey image as PNG bytes.
pub fn encode_gray_png(img: &GrayImage) -> Result<Vec<u8>> {
    encode_png(&img.data, img.width, img.height, image::ExtendedColorType::L8)
}

fn encode_png(data: &[u8], w: usize, h: usize, ct: image::ExtendedColorType) -> Result<Vec<u8>> {
    use image::ImageEncoder;
    let mut out = Vec::new();
    let enc = image::codecs::png::PngEncoder::new_with_quality(
        &mut out,
        image::codecs::png::CompressionType::Fast,
        image::codecs::png::FilterType::Adaptive,
    );
    enc.write_image(data, w as u32, h as u32, ct).map_err(|e| DataError::invalid("png", e.to_string()))?;
    Ok(out)
}

/// Encodes depth in metres as a 16-bit grey PNG in units of `scale` metres (0.001 for
/// millimetres), the inverse of [`depth_png_from_bytes`]: NaN holes and values outside
/// the 16-bit range become 0, the hole value.
pub fn encode_depth_png(img: &DepthImage, scale: f32) -> Result<Vec<u8>> {
    if !(scale.is_finite() && scale > 0.0) {
        return Err(DataError::invalid("depth_scale", format!("{scale} must be a positive number")));
    }
    let bytes: Vec<u8> = img
        .data
        .iter()
        .map(|&v| {
            let u = (v / scale).round();
            if u.is_finite() && (1.0..=65535.0).contains(&u) {
                u as u16
            } else {
                0
            }
        })
        .flat_map(u16::to_ne_bytes)
        .collect();
    encode_png(&bytes, img.width, img.height, image::ExtendedColorType::L16)
}

/// Writes an RGB PNG atomically.
pub fn save_rgb_png(path: &Path, img: &RgbImage) -> Result<()> {
    write_atomic(path, &encode_rgb_png(img)?)
}

/// Writes a grey PNG atomically.
pub fn save_gray_png(path: &Path, img: &GrayImage) -> Result<()> {
    write_atomic(path, &encode_gray_png(img)?)
}

/// Compression of written depth TIFFs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum DepthCompression {
    /// Uncompressed float32: fastest to write and read (noisy floats barely compress).
    #[default]
    None,
    /// LZW, as Jacquard's own files.
    Lzw,
}

/// Encodes depth as a float32 TIFF; holes are written as `hole_value` (Jacquard perfect
/// depth has none; stereo uses −1).
pub fn encode_depth_tiff(
    img: &DepthImage,
    hole_value: f32,
    compression: DepthCompression,
) -> Result<Vec<u8>> {
    use tiff::encoder::{colortype, Compression, TiffEncoder};
    let data: Vec<f32> = img.data.iter().map(|&v| if v.is_nan() { hole_value } else { v }).collect();
    let mut cur = Cursor::new(Vec::new());
    let err = |e: tiff::TiffError| DataError::invalid("tiff", e.to_string());
    let c = match compression {
        DepthCompression::None => Compression::Uncompressed,
        DepthCompression::Lzw => Compression::Lzw,
    };
    let mut enc = TiffEncoder::new(&mut cur).map_err(err)?.with_compression(c);
    enc.write_image::<colortype::Gray32Float>(img.width as u32, img.height as u32, &data).map_err(err)?;
    Ok(cur.into_inner())
}

/// Writes a depth TIFF atomically (see [`encode_depth_tiff`]).
pub fn save_depth_tiff(
    path: &Path,
    img: &DepthImage,
    hole_value: f32,
    compression: DepthCompression,
) -> Result<()> {
    write_atomic(path, &encode_depth_tiff(img, hole_value, compression)?)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn non_utf8_names_line() {
        let e = text_from_bytes(Path::new("a.txt"), b"1 2\n3 4\n\xff5 6\n".to_vec()).unwrap_err();
        assert!(matches!(e, DataError::NotText { line: 3, offset: 8, .. }), "{e}");
        assert_eq!(e.to_string(), "a.txt:3: not valid UTF-8 text (byte offset 8)");
    }

    #[test]
    fn jpeg_rgb_decodes_with_its_header_size_and_damage_is_named() {
        let mut img = RgbImage::new(40, 24);
        img.data.iter_mut().enumerate().for_each(|(i, v)| *v = ((i / 3) % 40 * 6) as u8);
        let jpeg = encode_rgb_jpeg(&img, 95).unwrap();
        assert_eq!(image_header(Path::new("a.jpg"), &jpeg).unwrap(), (ImageKind::Jpeg, 40, 24));
        let back = rgb_from_bytes(Path::new("a.jpg"), &jpeg).unwrap();
        assert_eq!((back.width, back.height), (40, 24));
        // Lossy, but close to the original.
        let err = back.data.iter().zip(&img.data).map(|(a, b)| (*a as i32 - *b as i32).abs()).max().unwrap();
        assert!(err < 40, "{err}");
        // The same bytes under a PNG name, a cut-off file and unknown bytes.
        assert_eq!(rgb_from_bytes(Path::new("a.png"), &jpeg).unwrap(), back);
        let e = rgb_from_bytes(Path::new("cut.jpg"), &jpeg[..jpeg.len() / 3]).unwrap_err().to_string();
        assert!(e.contains("cut.jpg"), "{e}");
        let e = rgb_from_bytes(Path::new("x.jpg"), b"GIF89a....").unwrap_err().to_string();
        assert!(e.contains("x.jpg") && e.contains("PNG or a JPEG"), "{e}");
    }

    /// Every PNG an RGB camera or an editor writes reads as 8-bit RGB: 16-bit samples rounded
    /// (65280 → 254 and 255 → 1, where `v >> 8` would give 255 and 0), alpha dropped (a fully
    /// transparent pixel keeps its colour), grey copied into R, G and B.
    #[test]
    fn rgb_pngs_of_every_depth_and_channel_layout_read_as_8_bit_rgb() {
        use image::{DynamicImage as D, ImageBuffer, Luma, LumaA, Rgb, Rgba};
        let png = |img: D| {
            let mut out = Cursor::new(Vec::new());
            img.write_to(&mut out, image::ImageFormat::Png).unwrap();
            out.into_inner()
        };
        let wide = [[65280, 255, 32896], [65535, 0, 384]];
        let narrow = [254, 1, 128, 255, 0, 1];
        let cases: Vec<(D, image::ColorType, Vec<u8>)> = vec![
            (
                D::ImageRgb8(ImageBuffer::from_fn(2, 1, |x, _| Rgb([x as u8, 2, 3]))),
                image::ColorType::Rgb8,
                vec![0, 2, 3, 1, 2, 3],
            ),
            (
                D::ImageRgba8(ImageBuffer::from_fn(2, 1, |x, _| Rgba([10 + x as u8, 20, 30, 255 * x as u8]))),
                image::ColorType::Rgba8,
                vec![10, 20, 30, 11, 20, 30],
            ),
            (
                D::ImageLuma8(ImageBuffer::from_fn(2, 1, |x, _| Luma([7 + 193 * x as u8]))),
                image::ColorType::L8,
                vec![7, 7, 7, 200, 200, 200],
            ),
            (
                D::ImageLumaA8(ImageBuffer::from_fn(2, 1, |x, _| LumaA([7 + 193 * x as u8, 128 * x as u8]))),
                image::ColorType::La8,
                vec![7, 7, 7, 200, 200, 200],
            ),
            (
                D::ImageRgb16(ImageBuffer::from_fn(2, 1, |x, _| Rgb(wide[x as usize]))),
                image::ColorType::Rgb16,
                narrow.to_vec(),
            ),
            (
                D::ImageRgba16(ImageBuffer::from_fn(2, 1, |x, _| {
                    let [r, g, b] = wide[x as usize];
                    Rgba([r, g, b, 65535 * x as u16])
                })),
                image::ColorType::Rgba16,
                narrow.to_vec(),
            ),
            (
                D::ImageLuma16(ImageBuffer::from_fn(2, 1, |x, _| Luma([[65280, 255][x as usize]]))),
                image::ColorType::L16,
                vec![254, 254, 254, 1, 1, 1],
            ),
            (
                D::ImageLumaA16(ImageBuffer::from_fn(2, 1, |x, _| {
                    LumaA([[65280, 255][x as usize], 65535 * (1 - x as u16)])
                })),
                image::ColorType::La16,
                vec![254, 254, 254, 1, 1, 1],
            ),
        ];
        for (img, color, want) in cases {
            let bytes = png(img);
            let p = Path::new("camera.png");
            assert_eq!(decode_png_bytes(p, &bytes).unwrap().color(), color, "the PNG holds {color:?}");
            let rgb = rgb_from_bytes(p, &bytes).unwrap_or_else(|e| panic!("{color:?}: {e}"));
            assert_eq!((rgb.width, rgb.height, &rgb.data), (2, 1, &want), "{color:?}");
        }
        let float = D::ImageRgb32F(ImageBuffer::from_pixel(2, 1, Rgb([0.5f32; 3])));
        let e = rgb_from_dynamic(Path::new("f.exr"), float).unwrap_err().to_string();
        assert!(e.starts_with("f.exr: ") && e.contains("8- or 16-bit") && e.contains("Rgb32F"), "{e}");
    }

    #[test]
    fn depth_tiff_round_trip_with_holes() {
        let d = DepthImage::from_raw(3, 2, vec![0.5, f32::NAN, 1.0, 2.0, 0.25, 0.75]);
        let bytes = encode_depth_tiff(&d, -1.0, DepthCompression::Lzw).unwrap();
        let back = depth_tiff_from_bytes(Path::new("x.tiff"), &bytes).unwrap();
        assert_eq!((back.width, back.height), (3, 2));
        assert!(back.data[1].is_nan());
        assert_eq!(back.data[5], 0.75);
    }

    #[test]
    fn depth_png_round_trip_in_millimetres() {
        let d = DepthImage::from_raw(3, 2, vec![0.5, f32::NAN, 1.0, 65.535, 0.001, 70.0]);
        let bytes = encode_depth_png(&d, 0.001).unwrap();
        let back = depth_png_from_bytes(Path::new("d.png"), &bytes, 0.001).unwrap();
        assert_eq!((back.width, back.height), (3, 2));
        assert_eq!(back.data[0], 0.5);
        assert!(back.data[1].is_nan() && back.data[5].is_nan(), "holes and out-of-range are 0 → NaN");
        assert!((back.data[3] - 65.535).abs() < 1e-4 && (back.data[4] - 0.001).abs() < 1e-7);
        assert!(encode_depth_png(&d, 0.0).unwrap_err().to_string().contains("depth_scale"));
    }

    /// Fuzzing found that `tiff` 0.10 indexes an empty vector (a panic) when a TIFF's
    /// SampleFormat tag holds no value; the same damage made here to a TIFF of ours.
    #[test]
    fn a_tiff_with_an_empty_sample_format_is_an_error() {
        let d = DepthImage::from_raw(4, 3, vec![1.0; 12]);
        let mut b = encode_depth_tiff(&d, -1.0, DepthCompression::None).unwrap();
        let ifd = u32::from_le_bytes(b[4..8].try_into().unwrap()) as usize;
        let entries = u16::from_le_bytes(b[ifd..ifd + 2].try_into().unwrap()) as usize;
        let sample_format = (0..entries)
            .map(|i| ifd + 2 + 12 * i)
            .find(|&e| u16::from_le_bytes(b[e..e + 2].try_into().unwrap()) == 339)
            .expect("our TIFFs carry SampleFormat");
        b[sample_format + 4..sample_format + 8].copy_from_slice(&0u32.to_le_bytes());
        let p = Path::new("sf.tiff");
        assert!(image_header(p, &b).unwrap_err().to_string().starts_with("sf.tiff: "));
        assert!(depth_tiff_from_bytes(p, &b).unwrap_err().to_string().starts_with("sf.tiff: "));
    }

    #[test]
    fn a_decoder_panic_is_an_error_naming_the_file() {
        let e = guarded::<()>(Path::new("bad.tiff"), "TIFF", || panic!("index out of bounds")).unwrap_err();
        assert_eq!(e.to_string(), "bad.tiff: the TIFF decoder failed on this file: index out of bounds");
        assert_eq!(guarded(Path::new("x"), "PNG", || Ok(3)).unwrap(), 3);
    }

    #[test]
    fn truncated_files_are_errors_not_panics() {
        let d = DepthImage::from_raw(64, 64, vec![1.0; 64 * 64]);
        let bytes = encode_depth_tiff(&d, -1.0, DepthCompression::None).unwrap();
        for cut in [0, 4, 8, 20, bytes.len() / 2, bytes.len() - 1] {
            assert!(depth_tiff_from_bytes(Path::new("t.tiff"), &bytes[..cut]).is_err(), "cut {cut}");
        }
        let png = encode_rgb_png(&RgbImage::new(32, 32)).unwrap();
        for cut in [0, 8, 30, png.len() / 2, png.len() - 5] {
            let e = decode_png_bytes(Path::new("t.png"), &png[..cut]);
            assert!(e.is_err(), "cut {cut}");
            assert!(e.unwrap_err().to_string().starts_with("t.png: "));
        }
    }

    #[test]
    fn atomic_write_leaves_no_temporary() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("out.bin");
        write_atomic(&p, b"abc").unwrap();
        write_atomic(&p, b"defg").unwrap();
        assert_eq!(std::fs::read(&p).unwrap(), b"defg");
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1);
        let e = write_atomic(&dir.path().join("no/such/dir/f"), b"x").unwrap_err();
        assert!(e.to_string().contains("no/such/dir/f"));
    }
}
