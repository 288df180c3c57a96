//! Colour images: 8- or 16-bit RGB(A) PNG as `[1, 3, H, W]` in 0–1, and the guess `depthc run`
//! makes for a PNG or EXR given for a graph input that is not one of the known input kinds.
//! Depth files are in [`crate::io::depth`].

use crate::error::{Error, Result};
use crate::exec::Tensor;
use crate::io::depth;
use std::path::Path;

/// Reads an RGB or RGBA PNG (8 or 16 bits per channel; alpha is dropped) as `[1, 3, H, W]` in
/// 0–1. A grey-scale image is an error naming the file and its channels.
pub fn read_rgb(path: &Path) -> Result<Tensor> {
    let img = image::ImageReader::open(path)
        .map_err(|e| Error::io(path, e))?
        .with_guessed_format()
        .map_err(|e| Error::io(path, e))?
        .decode()
        .map_err(|e| Error::io(path, format!("cannot decode image: {e}")))?;
    let colour = img.color();
    if !colour.has_color() {
        return Err(Error::io(
            path,
            format!(
                "expected a colour (RGB) image, got {} channel(s) ({colour:?})",
                colour.channel_count()
            ),
        ));
    }
    let (w, h) = (img.width() as usize, img.height() as usize);
    let mut data = vec![0f32; 3 * h * w];
    if colour.bytes_per_pixel() / colour.channel_count() > 1 {
        for (i, p) in img.to_rgb16().pixels().enumerate() {
            for c in 0..3 {
                data[c * h * w + i] = p[c] as f32 / 65535.0;
            }
        }
    } else {
        for (i, p) in img.to_rgb8().pixels().enumerate() {
            for c in 0..3 {
                data[c * h * w + i] = p[c] as f32 / 255.0;
            }
        }
    }
    Tensor::new(vec![1, 3, h, w], data)
}

/// Reads an image by extension, guessing what it holds: `.png` (16-bit single channel → KITTI
/// depth metres, otherwise colour 0–1) or `.exr` (one float channel).
pub fn read_image(path: &Path) -> Result<Tensor> {
    let ext = path
        .extension()
        .and_then(|e| e.to_str())
        .map(str::to_ascii_lowercase)
        .unwrap_or_default();
    match ext.as_str() {
        "exr" => depth::read_exr(path),
        "png" => match depth::read_depth_png(path, depth::KITTI_DEPTH_SCALE) {
            Ok(t) => Ok(t),
            Err(Error::Io { msg, .. }) if msg.starts_with("expected a 16-bit") => read_rgb(path),
            Err(e) => Err(e),
        },
        _ => Err(Error::io(
            path,
            "unsupported image type (use .png, .exr or .safetensors)",
        )),
    }
}
