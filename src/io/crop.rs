//! Windows of images: the named crops (`--crop kitti`), padding at the bottom and right (to a
//! model's `spatial_multiple`) and cropping back. Every crop of the project is computed here.
//!
//! Tensors are `[N, C, H, W]`; a [`Window`] is the part of an `H × W` image that is kept.

use crate::error::{Error, Result};
use crate::exec::Tensor;

/// The KITTI depth-completion crop, H × W: bottom-centre of the 375 × 1242 (or so) frames, as in
/// the official `val_selection_cropped` set.
pub const KITTI_CROP: (usize, usize) = (352, 1216);

/// The rectangle `top..top + height`, `left..left + width` of an image.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Window {
    pub top: usize,
    pub left: usize,
    pub height: usize,
    pub width: usize,
}

impl Window {
    /// The whole `h × w` image.
    pub fn full(h: usize, w: usize) -> Window {
        Window {
            top: 0,
            left: 0,
            height: h,
            width: w,
        }
    }

    /// The `h × w` window centred horizontally and anchored at the bottom of an `ih × iw` image
    /// (the KITTI convention: 352×1216 of 375×1242 is rows 23.. and columns 13..).
    pub fn bottom_centre(ih: usize, iw: usize, h: usize, w: usize) -> Result<Window> {
        if ih < h || iw < w {
            return Err(Error::input(
                "image",
                format!("{ih}x{iw} (HxW) is smaller than the crop {h}x{w}"),
            ));
        }
        Ok(Window {
            top: ih - h,
            left: (iw - w) / 2,
            height: h,
            width: w,
        })
    }
}

/// A crop applied to every image of a frame (depth, colour, ground truth, predictions).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Crop {
    None,
    /// Bottom-centre [`KITTI_CROP`]; a frame that already has that size is left as it is.
    Kitti,
}

impl Crop {
    pub const KNOWN: &'static str = "kitti";

    /// `None` → no crop, `Some("kitti")` → [`Crop::Kitti`]; anything else is an error naming
    /// `--crop` and the known crops.
    pub fn parse(s: Option<&str>) -> Result<Crop> {
        match s {
            None => Ok(Crop::None),
            Some("kitti") => Ok(Crop::Kitti),
            Some(other) => Err(Error::input(
                "--crop",
                format!("unknown crop '{other}' (known: {})", Crop::KNOWN),
            )),
        }
    }

    pub fn name(self) -> Option<&'static str> {
        match self {
            Crop::None => None,
            Crop::Kitti => Some("kitti"),
        }
    }

    /// The window this crop keeps of an `h × w` image.
    pub fn window(self, h: usize, w: usize) -> Result<Window> {
        match self {
            Crop::None => Ok(Window::full(h, w)),
            Crop::Kitti => Window::bottom_centre(h, w, KITTI_CROP.0, KITTI_CROP.1),
        }
    }

    /// Crops `[N, C, H, W]`; returns the crop (`t` itself when nothing is cut) and its window.
    pub fn apply(self, t: Tensor) -> Result<(Tensor, Window)> {
        let (_, _, h, w) = nchw(&t, "crop")?;
        let win = self.window(h, w)?;
        Ok((crop(t, &win)?, win))
    }
}

fn nchw(t: &Tensor, what: &str) -> Result<(usize, usize, usize, usize)> {
    match t.shape.as_slice() {
        [n, c, h, w] => Ok((*n, *c, *h, *w)),
        s => Err(Error::input(
            "image",
            format!("cannot {what} shape {s:?}: expected [N, C, H, W]"),
        )),
    }
}

/// The `win` part of `[N, C, H, W]` (`t` itself when `win` is the whole image).
pub fn crop(t: Tensor, win: &Window) -> Result<Tensor> {
    let (n, c, ih, iw) = nchw(&t, "crop")?;
    if win.top + win.height > ih || win.left + win.width > iw {
        return Err(Error::input(
            "image",
            format!("{ih}x{iw} (HxW) is smaller than the crop {win:?}"),
        ));
    }
    if (win.top, win.left, win.height, win.width) == (0, 0, ih, iw) {
        return Ok(t);
    }
    let mut data = Vec::with_capacity(n * c * win.height * win.width);
    for plane in 0..n * c {
        for y in win.top..win.top + win.height {
            let row = plane * ih * iw + y * iw + win.left;
            data.extend_from_slice(&t.data[row..row + win.width]);
        }
    }
    Tensor::new(vec![n, c, win.height, win.width], data)
}

/// `n` rounded up to a multiple of `m` (`m` ≤ 1: `n`).
pub fn round_up(n: usize, m: usize) -> usize {
    n.div_ceil(m.max(1)) * m.max(1)
}

/// Pads `[N, C, H, W]` at the bottom and right with `value` to `h × w` (at least its own size;
/// `t` itself when it has that size).
pub fn pad_bottom_right(t: Tensor, h: usize, w: usize, value: f32) -> Result<Tensor> {
    let (n, c, ih, iw) = nchw(&t, "pad")?;
    if ih > h || iw > w {
        return Err(Error::input(
            "image",
            format!("cannot pad {ih}x{iw} to the smaller {h}x{w}"),
        ));
    }
    if (ih, iw) == (h, w) {
        return Ok(t);
    }
    let mut data = vec![value; n * c * h * w];
    for plane in 0..n * c {
        for y in 0..ih {
            let src = plane * ih * iw + y * iw;
            let dst = plane * h * w + y * w;
            data[dst..dst + iw].copy_from_slice(&t.data[src..src + iw]);
        }
    }
    Tensor::new(vec![n, c, h, w], data)
}

/// The top-left `h × w` of `[N, C, H, W]`: undoes [`pad_bottom_right`] (`t` itself when it has
/// that size).
pub fn crop_top_left(t: Tensor, h: usize, w: usize) -> Result<Tensor> {
    crop(t, &Window::full(h, w))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn kitti_crop_is_bottom_centre() {
        assert_eq!(
            Crop::Kitti.window(375, 1242).unwrap(),
            Window {
                top: 23,
                left: 13,
                height: 352,
                width: 1216
            }
        );
        assert_eq!(
            Crop::Kitti.window(352, 1216).unwrap(),
            Window::full(352, 1216)
        );
        let e = Crop::Kitti.window(300, 1242).unwrap_err().to_string();
        assert!(e.contains("smaller than the crop"), "{e}");
        assert_eq!(Crop::None.window(7, 9).unwrap(), Window::full(7, 9));
        assert!(Crop::parse(Some("nyu"))
            .unwrap_err()
            .to_string()
            .contains("unknown crop 'nyu'"));
        // Values follow their pixels.
        let (h, w) = (375, 1242);
        let t = Tensor::new(vec![1, 1, h, w], (0..h * w).map(|i| i as f32).collect()).unwrap();
        let (c, win) = Crop::Kitti.apply(t).unwrap();
        assert_eq!(c.shape, vec![1, 1, 352, 1216]);
        assert_eq!(c.data[0], (23 * w + 13) as f32);
        assert_eq!(c.data[352 * 1216 - 1], ((h - 1) * w + 13 + 1215) as f32);
        assert_eq!((win.top, win.left), (23, 13));
    }

    #[test]
    fn pad_and_crop_back() {
        assert_eq!(round_up(37, 8), 40);
        assert_eq!(round_up(40, 8), 40);
        assert_eq!(round_up(5, 1), 5);
        let t = Tensor::new(vec![1, 1, 2, 3], vec![1., 2., 3., 4., 5., 6.]).unwrap();
        let p = pad_bottom_right(t.clone(), 4, 4, 0.0).unwrap();
        assert_eq!(p.shape, vec![1, 1, 4, 4]);
        assert_eq!(&p.data[..8], &[1., 2., 3., 0., 4., 5., 6., 0.]);
        assert!(p.data[8..].iter().all(|&v| v == 0.0));
        assert_eq!(crop_top_left(p, 2, 3).unwrap(), t);
        let p = pad_bottom_right(t.clone(), 3, 3, -1.0).unwrap();
        assert_eq!(&p.data[6..], &[-1., -1., -1.]);
        assert!(pad_bottom_right(t.clone(), 1, 3, 0.0).is_err());
        assert!(crop_top_left(t, 3, 3).is_err());
    }
}
