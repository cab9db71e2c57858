//! PNG / JPEG images through the `image` crate: colour images as RGB in 0..1 (grayscale
//! expanded to 3 channels, 16-bit scaled by 1/65535), raw 16-bit and 8-bit single-channel maps.

use crate::formats::check_len;
use crate::{Image, Plane};
use image::{DynamicImage, ImageBuffer, ImageFormat, ImageReader, Luma, Rgb};
use smf_core::{Error, Result};
use std::path::Path;

fn bad(path: &Path, message: impl std::fmt::Display) -> Error {
    Error::invalid(path.display().to_string(), message.to_string())
}

/// True when a JPEG's last start-of-scan marker is followed by the end-of-image marker: a file
/// cut short (a partial download or copy) has no end marker after its last scan, and the
/// decoder would otherwise fill the missing rows with grey without an error. Inside
/// entropy-coded data an `FF` byte is always followed by `00` or a restart marker, so `FF D9`
/// there can only be the real end.
pub(crate) fn jpeg_is_complete(bytes: &[u8]) -> bool {
    let Some(sos) = bytes.windows(2).rposition(|w| w == [0xFF, 0xDA]) else { return false };
    bytes[sos..].windows(2).any(|w| w == [0xFF, 0xD9])
}

fn decode(path: &Path) -> Result<DynamicImage> {
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    let reader = ImageReader::new(std::io::Cursor::new(&bytes)).with_guessed_format().map_err(|e| Error::io(path, e))?;
    let format = reader.format();
    let img = reader.decode().map_err(|e| bad(path, format!("cannot decode image: {e}")))?;
    if format == Some(ImageFormat::Jpeg) && !jpeg_is_complete(&bytes) {
        return Err(bad(path, "truncated JPEG: no end-of-image marker after the last scan (the file is cut short)"));
    }
    Ok(img)
}

/// Read a PNG or JPEG as RGB in 0..1; grayscale is expanded to 3 channels, alpha dropped.
pub fn read_image(path: impl AsRef<Path>) -> Result<Image> {
    let path = path.as_ref();
    let rgb = decode(path)?.to_rgb32f();
    let (width, height) = (rgb.width() as usize, rgb.height() as usize);
    Ok(Image { width, height, channels: 3, data: rgb.into_raw() })
}

/// Read a single-channel 16-bit PNG's raw values (KITTI / DrivingStereo disparity).
pub fn read_png16_raw(path: impl AsRef<Path>) -> Result<Plane<u16>> {
    let path = path.as_ref();
    match decode(path)? {
        DynamicImage::ImageLuma16(buf) => {
            Ok(Plane { width: buf.width() as usize, height: buf.height() as usize, data: buf.into_raw() })
        }
        other => Err(bad(path, format!("expected a 16-bit single-channel PNG, got {:?}", other.color()))),
    }
}

/// Read an 8-bit map (mask, label map); for multi-channel files the first channel is used.
pub fn read_u8_map(path: impl AsRef<Path>) -> Result<Plane<u8>> {
    let path = path.as_ref();
    let img = decode(path)?;
    let (width, height) = (img.width() as usize, img.height() as usize);
    let channels = match &img {
        DynamicImage::ImageLuma8(_) => 1,
        DynamicImage::ImageLumaA8(_) => 2,
        DynamicImage::ImageRgb8(_) => 3,
        DynamicImage::ImageRgba8(_) => 4,
        other => return Err(bad(path, format!("expected an 8-bit mask or label PNG, got {:?}", other.color()))),
    };
    let data = img.as_bytes().iter().step_by(channels).copied().collect();
    Ok(Plane { width, height, data })
}

fn quantize(v: f32, max: f32) -> f32 {
    (v.clamp(0.0, 1.0) * max).round()
}

/// Encode in memory (so an encoder error surfaces, not a buffered writer's dropped one), then
/// write through the crash-safe path (flush, fsync, checked, atomic rename).
fn save(path: &Path, img: DynamicImage) -> Result<()> {
    let mut bytes = std::io::Cursor::new(Vec::new());
    img.write_to(&mut bytes, ImageFormat::Png).map_err(|e| bad(path, format!("cannot encode PNG: {e}")))?;
    smf_core::fs::atomic_write(path, bytes.get_ref())
}

fn to_dynamic(path: &Path, img: &Image, sixteen: bool) -> Result<DynamicImage> {
    check_len(path, img.width, img.height, img.channels, img.data.len())?;
    let (w, h) = (img.width as u32, img.height as u32);
    let too_big = || bad(path, "image buffer does not match its size");
    Ok(match (img.channels, sixteen) {
        (1, false) => DynamicImage::ImageLuma8(
            ImageBuffer::<Luma<u8>, _>::from_raw(w, h, img.data.iter().map(|v| quantize(*v, 255.0) as u8).collect()).ok_or_else(too_big)?,
        ),
        (3, false) => DynamicImage::ImageRgb8(
            ImageBuffer::<Rgb<u8>, _>::from_raw(w, h, img.data.iter().map(|v| quantize(*v, 255.0) as u8).collect()).ok_or_else(too_big)?,
        ),
        (1, true) => DynamicImage::ImageLuma16(
            ImageBuffer::<Luma<u16>, _>::from_raw(w, h, img.data.iter().map(|v| quantize(*v, 65535.0) as u16).collect()).ok_or_else(too_big)?,
        ),
        (3, true) => DynamicImage::ImageRgb16(
            ImageBuffer::<Rgb<u16>, _>::from_raw(w, h, img.data.iter().map(|v| quantize(*v, 65535.0) as u16).collect()).ok_or_else(too_big)?,
        ),
        (c, _) => return Err(bad(path, format!("cannot write a {c}-channel PNG (1 or 3 channels)"))),
    })
}

/// Write a 1- or 3-channel image with values in 0..1 as an 8-bit PNG.
pub fn write_png8(path: impl AsRef<Path>, img: &Image) -> Result<()> {
    let path = path.as_ref();
    save(path, to_dynamic(path, img, false)?)
}

/// Write a 1- or 3-channel image with values in 0..1 as a 16-bit PNG.
pub fn write_png16(path: impl AsRef<Path>, img: &Image) -> Result<()> {
    let path = path.as_ref();
    save(path, to_dynamic(path, img, true)?)
}

/// Write raw 16-bit values as a single-channel PNG (the KITTI disparity encoding).
pub(crate) fn write_png16_raw(path: &Path, plane: &Plane<u16>) -> Result<()> {
    let buf = ImageBuffer::<Luma<u16>, _>::from_raw(plane.width as u32, plane.height as u32, plane.data.clone())
        .ok_or_else(|| bad(path, "buffer does not match its size"))?;
    save(path, DynamicImage::ImageLuma16(buf))
}
