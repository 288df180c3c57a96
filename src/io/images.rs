//! Depth and colour images: KITTI uint16 depth PNG (metres = value / 256, 0 = no measurement),
//! single-channel float EXR (metres), RGB PNG/JPEG-free colour input (PNG only), and the
//! KITTI bottom-centre crop.

use crate::error::{Error, Result};
use crate::exec::Tensor;
use std::path::Path;

/// KITTI's depth PNG scale: metres = value / 256.
pub const KITTI_DEPTH_SCALE: f32 = 256.0;

/// Reads a KITTI-style uint16 depth PNG as `[1, 1, H, W]` metres.
pub fn read_depth_png(path: &Path, scale: f32) -> Result<Tensor> {
    let img = image::ImageReader::open(path)
        .map_err(|e| Error::io(path, e))?
        .with_guessed_format()
        .map_err(|e| Error::io(path, e))?
        .decode()
        .map_err(|e| Error::io(path, format!("cannot decode PNG: {e}")))?;
    let (w, h) = (img.width() as usize, img.height() as usize);
    match img {
        image::DynamicImage::ImageLuma16(buf) => {
            let data = buf
                .into_raw()
                .into_iter()
                .map(|v| v as f32 / scale)
                .collect();
            Tensor::new(vec![1, 1, h, w], data)
        }
        other => Err(Error::io(
            path,
            format!(
                "expected a 16-bit single-channel depth PNG, got {:?}",
                other.color()
            ),
        )),
    }
}

/// Writes `[1, 1, H, W]` metres as a uint16 PNG: round(m · scale), clamped to 0..=65535.
pub fn write_depth_png(path: &Path, depth: &Tensor, scale: f32) -> Result<()> {
    let (h, w) = hw(depth, path)?;
    let raw: Vec<u16> = depth
        .data
        .iter()
        .map(|&m| {
            if m.is_finite() {
                (m * scale).round().clamp(0.0, 65535.0) as u16
            } else {
                0
            }
        })
        .collect();
    let buf = image::ImageBuffer::<image::Luma<u16>, Vec<u16>>::from_raw(w as u32, h as u32, raw)
        .ok_or_else(|| Error::io(path, "image buffer size mismatch"))?;
    buf.save_with_format(path, image::ImageFormat::Png)
        .map_err(|e| Error::io(path, e))
}

/// Reads an RGB(A) 8-bit PNG as `[1, 3, H, W]` in 0–1.
pub fn read_rgb(path: &Path) -> Result<Tensor> {
    let img = image::ImageReader::open(path)
        .map_err(|e| Error::io(path, e))?
        .with_guessed_format()
        .map_err(|e| Error::io(path, e))?
        .decode()
        .map_err(|e| Error::io(path, format!("cannot decode image: {e}")))?
        .to_rgb8();
    let (w, h) = (img.width() as usize, img.height() as usize);
    let mut data = vec![0f32; 3 * h * w];
    for (i, p) in img.pixels().enumerate() {
        for c in 0..3 {
            data[c * h * w + i] = p[c] as f32 / 255.0;
        }
    }
    Tensor::new(vec![1, 3, h, w], data)
}

/// Reads the first channel of the first layer of an EXR file as `[1, 1, H, W]`.
pub fn read_exr(path: &Path) -> Result<Tensor> {
    use exr::prelude::{read, ReadChannels, ReadLayers};
    let image = read()
        .no_deep_data()
        .largest_resolution_level()
        .all_channels()
        .first_valid_layer()
        .all_attributes()
        .from_file(path)
        .map_err(|e| Error::io(path, format!("cannot read EXR: {e}")))?;
    let layer = &image.layer_data;
    let size = layer.size;
    let channels = &layer.channel_data.list;
    // Prefer a channel named like depth; otherwise the first one.
    let pick = channels
        .iter()
        .find(|c| ["Z", "depth", "Y", "R"].iter().any(|n| c.name.eq(*n)))
        .or_else(|| channels.first())
        .ok_or_else(|| Error::io(path, "EXR has no channels"))?;
    let data: Vec<f32> = pick.sample_data.values_as_f32().collect();
    Tensor::new(vec![1, 1, size.height(), size.width()], data)
}

/// Writes `[1, 1, H, W]` as a single-channel float EXR (channel "Z").
pub fn write_exr(path: &Path, t: &Tensor) -> Result<()> {
    use exr::prelude::{
        AnyChannel, AnyChannels, Encoding, FlatSamples, Image, Layer, LayerAttributes,
        WritableImage,
    };
    let (h, w) = hw(t, path)?;
    let channel = AnyChannel::new("Z", FlatSamples::F32(t.data.clone()));
    let layer = Layer::new(
        (w, h),
        LayerAttributes::named("depth"),
        Encoding::FAST_LOSSLESS,
        AnyChannels::sort(std::iter::once(channel).collect()),
    );
    Image::from_layer(layer)
        .write()
        .to_file(path)
        .map_err(|e| Error::io(path, format!("cannot write EXR: {e}")))
}

fn hw(t: &Tensor, path: &Path) -> Result<(usize, usize)> {
    match t.shape.as_slice() {
        [1, 1, h, w] => Ok((*h, *w)),
        s => Err(Error::io(
            path,
            format!("can only write a [1, 1, H, W] image, got {s:?}"),
        )),
    }
}

/// Crops `[N, C, H, W]` to `h × w`, centred horizontally and anchored at the bottom (the KITTI
/// convention: 352×1216 from 375×1242 takes rows 23.. and columns 13..).
pub fn crop_bottom_center(t: &Tensor, h: usize, w: usize) -> Result<Tensor> {
    let [n, c, ih, iw] = match t.shape.as_slice() {
        [n, c, ih, iw] => [*n, *c, *ih, *iw],
        s => return Err(Error::input("image", format!("cannot crop shape {s:?}"))),
    };
    if ih < h || iw < w {
        return Err(Error::input(
            "image",
            format!("{ih}x{iw} is smaller than the crop {h}x{w}"),
        ));
    }
    let (top, left) = (ih - h, (iw - w) / 2);
    let mut data = Vec::with_capacity(n * c * h * w);
    for plane in 0..n * c {
        for y in top..top + h {
            let row = plane * ih * iw + y * iw + left;
            data.extend_from_slice(&t.data[row..row + w]);
        }
    }
    Tensor::new(vec![n, c, h, w], data)
}

/// Reads an input image by extension: `.png` (16-bit → depth metres, 8-bit → RGB 0–1) or `.exr`.
pub fn read_image(path: &Path) -> Result<Tensor> {
    let ext = path
        .extension()
        .and_then(|e| e.to_str())
        .map(str::to_ascii_lowercase)
        .unwrap_or_default();
    match ext.as_str() {
        "exr" => read_exr(path),
        "png" => match read_depth_png(path, KITTI_DEPTH_SCALE) {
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
