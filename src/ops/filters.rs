//! Smoothing filters (`shaders/filters.wgsl`) with OpenCV semantics, each channel plane on its
//! own except where noted: `median_blur` (`cv2.medianBlur`, border replicate), `gaussian_blur`
//! (`cv2.GaussianBlur`, border reflect-101) and `bilateral_filter` (`cv2.bilateralFilter`,
//! border reflect-101; the range distance is taken over all channels of a pixel).

use super::kernel::uniform_struct;
use super::morphology::{check_rows_grid, grid_rows};
use super::{numel, Bind, BuildCtx, KernelDef, Op, Shape, Step, Uniform, UniformDecl};
use crate::device::Kernel;
use crate::error::Result;
use std::sync::Arc;

const FAMILY: &str = "filters";
const WGSL: &str = include_str!("../../shaders/filters.wgsl");
/// Invocations per workgroup of every kernel: pixels of one row (the shader's `WG_SIZE`).
const WG: u32 = 64;

uniform_struct! {
    struct MedianParams {
        total: u32,
        h: u32,
        w: u32,
        _pad: u32,
    }
}

uniform_struct! {
    struct GaussParams {
        total: u32,
        h: u32,
        w: u32,
        _pad: u32,
    }
}

uniform_struct! {
    struct BilateralParams {
        total: u32,
        c: u32,
        h: u32,
        w: u32,
        color_coeff: f32,
        _p0: u32,
        _p1: u32,
        _p2: u32,
    }
}

static MEDIAN_BLUR3: KernelDef = KernelDef {
    family: FAMILY,
    wgsl: WGSL,
    entry: "median_blur3_f32",
    uniform: UniformDecl::of::<MedianParams>(),
    bindings: 3,
    workgroup_size: WG,
};

static MEDIAN_BLUR5: KernelDef = KernelDef {
    family: FAMILY,
    wgsl: WGSL,
    entry: "median_blur5_f32",
    uniform: UniformDecl::of::<MedianParams>(),
    bindings: 3,
    workgroup_size: WG,
};

static GAUSSIAN_BLUR: KernelDef = KernelDef {
    family: FAMILY,
    wgsl: WGSL,
    entry: "gaussian_blur_f32",
    uniform: UniformDecl::of::<GaussParams>(),
    bindings: 4,
    workgroup_size: WG,
};

static BILATERAL_FILTER: KernelDef = KernelDef {
    family: FAMILY,
    wgsl: WGSL,
    entry: "bilateral_filter_f32",
    uniform: UniformDecl::of::<BilateralParams>(),
    bindings: 4,
    workgroup_size: WG,
};

/// `median_blur5_f32` on 4 pixels of a row per invocation (vec4 loads and stores), W % 4 == 0.
static MEDIAN_BLUR5_X4: KernelDef = KernelDef {
    family: FAMILY,
    wgsl: WGSL,
    entry: "median_blur5_x4_f32",
    uniform: UniformDecl::of::<MedianParams>(),
    bindings: 3,
    workgroup_size: WG,
};

/// `gaussian_blur_f32` on 4 pixels of a row per invocation, W % 4 == 0 and a kernel at most 9
/// wide (`GB_RW` ≤ `GB_X4_MAX_RW`).
static GAUSSIAN_BLUR_X4: KernelDef = KernelDef {
    family: FAMILY,
    wgsl: WGSL,
    entry: "gaussian_blur_x4_f32",
    uniform: UniformDecl::of::<GaussParams>(),
    bindings: 4,
    workgroup_size: WG,
};

/// Widest radius along W the four-pixel Gaussian reads from its 3 vec4s per row.
const GB_X4_MAX_RW: usize = 4;

pub(crate) static KERNELS: &[&KernelDef] = &[
    &MEDIAN_BLUR3,
    &MEDIAN_BLUR5,
    &MEDIAN_BLUR5_X4,
    &GAUSSIAN_BLUR,
    &GAUSSIAN_BLUR_X4,
    &BILATERAL_FILTER,
];

/// The one-pixel kernel, or the four-pixel one (`x4`, where built) for rows with W % 4 == 0, and
/// its workgroup grid (`grid_rows`, in groups of 4 pixels for the latter).
fn pick_rows<'k>(
    one: &'k Arc<Kernel>,
    x4: Option<&'k Arc<Kernel>>,
    s: &Shape,
) -> (&'k Arc<Kernel>, [u32; 3]) {
    let [_, y, z] = grid_rows(s, WG);
    match x4.filter(|_| s[3] % 4 == 0) {
        Some(k) => (k, [(s[3] / 4).div_ceil(WG as usize).max(1) as u32, y, z]),
        None => (one, grid_rows(s, WG)),
    }
}

fn image_shape(inputs: &[Shape]) -> std::result::Result<Vec<Shape>, String> {
    check_rows_grid(&inputs[0])?;
    Ok(vec![inputs[0].clone()])
}

// ---- median_blur -------------------------------------------------------------------------------

struct Median {
    kernel: Arc<Kernel>,
    /// Four pixels per invocation (ksize 5).
    kernel_x4: Option<Arc<Kernel>>,
    ksize: usize,
}

/// `median_blur`: x `[N, C, H, W]` → y; attr `ksize` 5 (3 or 5, as OpenCV for float images).
pub fn build_median_blur(ctx: &BuildCtx) -> Result<Box<dyn Op>> {
    ctx.expect_arity(1..=1, 1)?;
    ctx.expect_params(&[], &[])?;
    let attrs = ctx.attrs();
    let ksize = attrs.usize("ksize", 5)?;
    attrs.finish("median_blur")?;
    let def = match ksize {
        3 => &MEDIAN_BLUR3,
        5 => &MEDIAN_BLUR5,
        _ => {
            return Err(ctx.err(format!(
                "ksize must be 3 or 5 (the sizes OpenCV supports for float images), got {ksize}"
            )))
        }
    };
    let kernel_x4 = match ksize {
        5 => Some(ctx.kernel(&MEDIAN_BLUR5_X4, &[])?),
        _ => None,
    };
    Ok(Box::new(Median {
        kernel: ctx.kernel(def, &[])?,
        kernel_x4,
        ksize,
    }))
}

impl Op for Median {
    fn output_shapes(&self, inputs: &[Shape]) -> std::result::Result<Vec<Shape>, String> {
        image_shape(inputs)
    }
    fn flops(&self, inputs: &[Shape], _: &[Shape]) -> u64 {
        (numel(&inputs[0]) * if self.ksize == 3 { 48 } else { 226 }) as u64
    }
    fn encode(&self, inputs: &[Shape], _: &[Shape]) -> Vec<Step> {
        let params = MedianParams {
            total: numel(&inputs[0]) as u32,
            h: inputs[0][2] as u32,
            w: inputs[0][3] as u32,
            _pad: 0,
        };
        let (kernel, workgroups) = pick_rows(&self.kernel, self.kernel_x4.as_ref(), &inputs[0]);
        vec![Step::Dispatch {
            kernel: kernel.clone(),
            uniform: Uniform::of(&params),
            binds: vec![Bind::Input(0), Bind::Output(0)],
            workgroups,
        }]
    }
}

// ---- gaussian_blur -----------------------------------------------------------------------------

/// OpenCV's `getGaussianKernel(n, sigma, CV_32F)`: its fixed tables for n = 1, 3, 5, 7, 9 when
/// `sigma <= 0`, else samples of a Gaussian (sigma `0.15 n + 0.35` when `sigma <= 0`),
/// normalised to sum 1.
pub fn gaussian_kernel(n: usize, sigma: f64) -> Vec<f32> {
    const SMALL: [&[f64]; 5] = [
        &[1.0],
        &[0.25, 0.5, 0.25],
        &[0.0625, 0.25, 0.375, 0.25, 0.0625],
        &[
            0.03125, 0.109375, 0.21875, 0.28125, 0.21875, 0.109375, 0.03125,
        ],
        &[
            4.0 / 256.0,
            13.0 / 256.0,
            30.0 / 256.0,
            51.0 / 256.0,
            60.0 / 256.0,
            51.0 / 256.0,
            30.0 / 256.0,
            13.0 / 256.0,
            4.0 / 256.0,
        ],
    ];
    let fixed = (n % 2 == 1 && n <= 9 && sigma <= 0.0).then(|| SMALL[n / 2]);
    let sigma = if sigma > 0.0 {
        sigma
    } else {
        ((n as f64 - 1.0) * 0.5 - 1.0) * 0.3 + 0.8
    };
    let scale2 = -0.5 / (sigma * sigma);
    let raw: Vec<f32> = (0..n)
        .map(|i| {
            let x = i as f64 - (n as f64 - 1.0) * 0.5;
            fixed.map_or_else(|| (scale2 * x * x).exp(), |t| t[i]) as f32
        })
        .collect();
    let sum: f64 = raw.iter().map(|&v| v as f64).sum();
    raw.iter().map(|&v| (v as f64 / sum) as f32).collect()
}

struct Gaussian {
    kernel: Arc<Kernel>,
    /// Four pixels per invocation (kernels at most `2 GB_X4_MAX_RW + 1` wide).
    kernel_x4: Option<Arc<Kernel>>,
    weights: Arc<wgpu::Buffer>,
    ksize: [usize; 2],
}

/// `gaussian_blur`: x `[N, C, H, W]` → y; attrs `ksize` [5,5] (odd, per axis), `sigma` 0.0
/// (both axes; 0 derives each axis' sigma from its ksize as OpenCV).
pub fn build_gaussian_blur(ctx: &BuildCtx) -> Result<Box<dyn Op>> {
    ctx.expect_arity(1..=1, 1)?;
    ctx.expect_params(&[], &[])?;
    let attrs = ctx.attrs();
    let ksize = attrs.pair("ksize", 5, 1)?;
    let sigma = attrs.f32("sigma", 0.0)?;
    attrs.finish("gaussian_blur")?;
    if ksize[0] % 2 == 0 || ksize[1] % 2 == 0 || ksize[0] > 255 || ksize[1] > 255 {
        return Err(ctx.err(format!(
            "ksize must be odd and at most 255 along each axis, got {ksize:?}"
        )));
    }
    if !(sigma >= 0.0 && sigma.is_finite()) {
        return Err(ctx.err(format!(
            "sigma must be a finite number >= 0 (0: from ksize), got {sigma}"
        )));
    }
    let mut w = gaussian_kernel(ksize[0], sigma as f64);
    w.extend(gaussian_kernel(ksize[1], sigma as f64));
    let radii = [
        ("GB_RH", (ksize[0] / 2) as f64),
        ("GB_RW", (ksize[1] / 2) as f64),
    ];
    let kernel_x4 = if ksize[1] / 2 <= GB_X4_MAX_RW {
        Some(ctx.kernel(&GAUSSIAN_BLUR_X4, &radii)?)
    } else {
        None
    };
    Ok(Box::new(Gaussian {
        kernel: ctx.kernel(&GAUSSIAN_BLUR, &radii)?,
        kernel_x4,
        weights: ctx.upload("weights", &w)?,
        ksize,
    }))
}

impl Op for Gaussian {
    fn output_shapes(&self, inputs: &[Shape]) -> std::result::Result<Vec<Shape>, String> {
        image_shape(inputs)
    }
    fn flops(&self, inputs: &[Shape], _: &[Shape]) -> u64 {
        (numel(&inputs[0]) * 2 * (self.ksize[0] * self.ksize[1] + self.ksize[0])) as u64
    }
    fn encode(&self, inputs: &[Shape], _: &[Shape]) -> Vec<Step> {
        let params = GaussParams {
            total: numel(&inputs[0]) as u32,
            h: inputs[0][2] as u32,
            w: inputs[0][3] as u32,
            _pad: 0,
        };
        let (kernel, workgroups) = pick_rows(&self.kernel, self.kernel_x4.as_ref(), &inputs[0]);
        vec![Step::Dispatch {
            kernel: kernel.clone(),
            uniform: Uniform::of(&params),
            binds: vec![
                Bind::Input(0),
                Bind::Param(self.weights.clone()),
                Bind::Output(0),
            ],
            workgroups,
        }]
    }
}

// ---- bilateral_filter --------------------------------------------------------------------------

/// The taps of OpenCV's bilateral window of radius `r`: `(dy, dx, spatial weight)` for every
/// offset with `dy² + dx² ≤ r²`, row-major, weight `exp(−(dy² + dx²) / (2 sigma_space²))`.
pub fn bilateral_taps(r: i32, sigma_space: f64) -> Vec<(i32, i32, f32)> {
    let coeff = -0.5 / (sigma_space * sigma_space);
    let mut taps = Vec::new();
    for dy in -r..=r {
        for dx in -r..=r {
            let d2 = (dy * dy + dx * dx) as f64;
            if d2.sqrt() <= r as f64 {
                taps.push((dy, dx, (d2 * coeff).exp() as f32));
            }
        }
    }
    taps
}

struct Bilateral {
    /// One channel, and several (the range distance sums over channels).
    kernel: Arc<Kernel>,
    kernel_multi: Arc<Kernel>,
    space: Arc<wgpu::Buffer>,
    count: usize,
    color_coeff: f32,
}

/// `bilateral_filter`: x `[N, C, H, W]` → y; attrs `diameter` 5 (odd, ≥ 3; radius d/2),
/// `sigma_color` 1.0, `sigma_space` 1.0 (both > 0).
pub fn build_bilateral_filter(ctx: &BuildCtx) -> Result<Box<dyn Op>> {
    ctx.expect_arity(1..=1, 1)?;
    ctx.expect_params(&[], &[])?;
    let attrs = ctx.attrs();
    let d = attrs.usize("diameter", 5)?;
    let sigma_color = attrs.f32("sigma_color", 1.0)?;
    let sigma_space = attrs.f32("sigma_space", 1.0)?;
    attrs.finish("bilateral_filter")?;
    if d < 3 || d % 2 == 0 || d > 63 {
        return Err(ctx.err(format!("diameter must be odd, from 3 to 63, got {d}")));
    }
    for (name, s) in [("sigma_color", sigma_color), ("sigma_space", sigma_space)] {
        if !(s > 0.0 && s.is_finite()) {
            return Err(ctx.err(format!("{name} must be a finite number > 0, got {s}")));
        }
    }
    let r = (d / 2) as i32;
    let taps = bilateral_taps(r, sigma_space as f64);
    // Spatial weights as a (2r + 1)² table (0 outside the disc, where the shader never reads).
    let side = (2 * r + 1) as usize;
    let mut table = vec![0f32; side * side];
    for &(dy, dx, w) in &taps {
        table[(dy + r) as usize * side + (dx + r) as usize] = w;
    }
    let color_coeff = (-0.5 / (sigma_color as f64 * sigma_color as f64)) as f32;
    let kernel = |multi: bool| {
        ctx.kernel(
            &BILATERAL_FILTER,
            &[("BF_R", r as f64), ("BF_MULTI", multi as u8 as f64)],
        )
    };
    Ok(Box::new(Bilateral {
        kernel: kernel(false)?,
        kernel_multi: kernel(true)?,
        space: ctx.upload("space_weights", &table)?,
        count: taps.len(),
        color_coeff,
    }))
}

impl Op for Bilateral {
    fn output_shapes(&self, inputs: &[Shape]) -> std::result::Result<Vec<Shape>, String> {
        image_shape(inputs)
    }
    fn flops(&self, inputs: &[Shape], _: &[Shape]) -> u64 {
        (numel(&inputs[0]) * self.count * (6 + 2 * inputs[0][1])) as u64
    }
    fn encode(&self, inputs: &[Shape], _: &[Shape]) -> Vec<Step> {
        let x = &inputs[0];
        let params = BilateralParams {
            total: numel(x) as u32,
            c: x[1] as u32,
            h: x[2] as u32,
            w: x[3] as u32,
            color_coeff: self.color_coeff,
            _p0: 0,
            _p1: 0,
            _p2: 0,
        };
        vec![Step::Dispatch {
            kernel: if x[1] > 1 {
                self.kernel_multi.clone()
            } else {
                self.kernel.clone()
            },
            uniform: Uniform::of(&params),
            binds: vec![
                Bind::Input(0),
                Bind::Param(self.space.clone()),
                Bind::Output(0),
            ],
            workgroups: grid_rows(x, WG),
        }]
    }
}

#[cfg(test)]
mod tests {
    use super::{bilateral_taps, gaussian_kernel};
    // The references below do not call `gaussian_kernel` or `bilateral_taps`: their weights are
    // written here from OpenCV's definitions, so a wrong engine kernel cannot agree with itself.
    use crate::exec::Tensor;
    use crate::testing::{assert_close, dispatched_entries, run_op, Rng};
    use serde_json::json;

    /// W % 4 != 0 (one pixel per invocation), then W % 4 == 0 (the four-pixel kernels: W = 4 is
    /// one vec4 with both borders, 8 has no interior vec4, 16 has some), odd H, batch 2.
    const SHAPES: [[usize; 4]; 9] = [
        [2, 1, 9, 13],
        [1, 3, 7, 5],
        [2, 3, 1, 11],
        [1, 1, 11, 1],
        [1, 1, 2, 3],
        [2, 1, 9, 16],
        [1, 3, 7, 4],
        [2, 3, 1, 8],
        [1, 1, 11, 20],
    ];

    /// Asserts the kernel `op` dispatches on `shape` is the four-pixel one iff `x4` says so.
    fn assert_x4(op: &str, attrs: &serde_json::Value, shape: &[usize], x4: bool) {
        let got = dispatched_entries(op, attrs.clone(), &[shape.to_vec()], 1);
        assert_eq!(got.len(), 1, "{op} {attrs} on {shape:?}: {got:?}");
        assert_eq!(
            got[0].contains("_x4_"),
            x4,
            "{op} {attrs} on {shape:?}: {got:?}"
        );
    }

    /// OpenCV's borderInterpolate for BORDER_REFLECT_101.
    fn reflect101(mut p: i64, n: i64) -> usize {
        if n == 1 {
            return 0;
        }
        while p < 0 || p >= n {
            p = if p < 0 { -p } else { 2 * n - 2 - p };
        }
        p as usize
    }

    fn at(x: &Tensor, n: usize, c: usize, y: usize, xx: usize) -> f64 {
        let [_, cs, h, w] = [x.shape[0], x.shape[1], x.shape[2], x.shape[3]];
        x.data[((n * cs + c) * h + y) * w + xx] as f64
    }

    fn map_pixels(x: &Tensor, f: impl Fn(usize, usize, usize, usize) -> f64) -> Tensor {
        let [n, c, h, w] = [x.shape[0], x.shape[1], x.shape[2], x.shape[3]];
        let mut y = Tensor::zeros(x.shape.clone());
        for a in 0..n {
            for b in 0..c {
                for i in 0..h {
                    for j in 0..w {
                        y.data[((a * c + b) * h + i) * w + j] = f(a, b, i, j) as f32;
                    }
                }
            }
        }
        y
    }

    fn median_ref(x: &Tensor, k: usize) -> Tensor {
        let (h, w) = (x.shape[2] as i64, x.shape[3] as i64);
        let r = (k / 2) as i64;
        map_pixels(x, |n, c, i, j| {
            let mut v = Vec::new();
            for dy in -r..=r {
                for dx in -r..=r {
                    let yy = (i as i64 + dy).clamp(0, h - 1) as usize;
                    let xx = (j as i64 + dx).clamp(0, w - 1) as usize;
                    v.push(at(x, n, c, yy, xx));
                }
            }
            v.sort_by(|a, b| a.total_cmp(b));
            v[v.len() / 2]
        })
    }

    /// `exp(−x²/(2σ²))` over n taps centred on 0, normalised to sum 1: cv2.getGaussianKernel
    /// for sigma > 0.
    fn gaussian_weights(n: usize, sigma: f64) -> Vec<f32> {
        let r = (n / 2) as f64;
        let raw: Vec<f64> = (0..n)
            .map(|i| (-(i as f64 - r).powi(2) / (2.0 * sigma * sigma)).exp())
            .collect();
        let sum: f64 = raw.iter().sum();
        raw.iter().map(|v| (v / sum) as f32).collect()
    }

    /// A fixed OpenCV table (sigma ≤ 0): integer weights over their sum.
    fn table(weights: &[f64]) -> Vec<f32> {
        let sum: f64 = weights.iter().sum();
        weights.iter().map(|v| (v / sum) as f32).collect()
    }

    fn gaussian_ref(x: &Tensor, ky: &[f32], kx: &[f32]) -> Tensor {
        let (h, w) = (x.shape[2] as i64, x.shape[3] as i64);
        let (rh, rw) = ((ky.len() / 2) as i64, (kx.len() / 2) as i64);
        map_pixels(x, |n, c, i, j| {
            let mut acc = 0f64;
            for dy in -rh..=rh {
                for dx in -rw..=rw {
                    let v = at(
                        x,
                        n,
                        c,
                        reflect101(i as i64 + dy, h),
                        reflect101(j as i64 + dx, w),
                    );
                    acc += ky[(dy + rh) as usize] as f64 * kx[(dx + rw) as usize] as f64 * v;
                }
            }
            acc
        })
    }

    fn bilateral_ref(x: &Tensor, d: usize, sc: f64, ss: f64) -> Tensor {
        let (cs, h, w) = (x.shape[1], x.shape[2] as i64, x.shape[3] as i64);
        let r = (d / 2) as i64;
        map_pixels(x, |n, c, i, j| {
            let (mut sum, mut wsum) = (0f64, 0f64);
            for dy in -r..=r {
                for dx in -r..=r {
                    if dy * dy + dx * dx > r * r {
                        continue;
                    }
                    let (yy, xx) = (reflect101(i as i64 + dy, h), reflect101(j as i64 + dx, w));
                    let dist: f64 = (0..cs)
                        .map(|cc| (at(x, n, cc, yy, xx) - at(x, n, cc, i, j)).abs())
                        .sum();
                    let wt = (-((dy * dy + dx * dx) as f64) / (2.0 * ss * ss)).exp()
                        * (-dist * dist / (2.0 * sc * sc)).exp();
                    sum += wt * at(x, n, c, yy, xx);
                    wsum += wt;
                }
            }
            sum / wsum
        })
    }

    fn input(rng: &mut Rng, shape: &[usize]) -> Tensor {
        let n: usize = shape.iter().product();
        // Depth-like: sparse, so the median sees many ties at 0.
        Tensor::new(shape.to_vec(), rng.sparse(n, 0.6, 1.0, 4.0)).unwrap()
    }

    #[test]
    fn median_blur_matches_reference() {
        let mut rng = Rng::fresh("median_blur_matches_reference");
        for shape in SHAPES {
            let x = input(&mut rng, &shape);
            for k in [3, 5] {
                let got = run_op(
                    "median_blur",
                    json!({"ksize": k}),
                    &[],
                    std::slice::from_ref(&x),
                    1,
                )
                .unwrap();
                let want = median_ref(&x, k);
                // A median is one of the inputs: exact.
                assert_eq!(got[0].data, want.data, "median_blur {k} on {shape:?}");
                assert_x4(
                    "median_blur",
                    &json!({"ksize": k}),
                    &shape,
                    k == 5 && shape[3] % 4 == 0,
                );
            }
        }
        // Dense values with no ties as well, for both kernels.
        for shape in [vec![2, 1, 6, 7], vec![2, 1, 5, 12]] {
            let n = shape.iter().product();
            let x = Tensor::new(shape.clone(), rng.vec(n, -1.0, 1.0)).unwrap();
            let got = run_op("median_blur", json!({}), &[], std::slice::from_ref(&x), 1).unwrap();
            assert_eq!(
                got[0].data,
                median_ref(&x, 5).data,
                "median_blur 5 dense {shape:?}"
            );
        }
    }

    #[test]
    fn gaussian_kernel_matches_opencv() {
        assert_eq!(
            gaussian_kernel(5, 0.0),
            vec![0.0625, 0.25, 0.375, 0.25, 0.0625]
        );
        assert_eq!(gaussian_kernel(1, 0.0), vec![1.0]);
        // cv2.getGaussianKernel(9, 0): OpenCV's table [4, 13, 30, 51, 60, ...] / 256.
        assert_eq!(
            gaussian_kernel(9, 0.0)[..5],
            [0.015625, 0.05078125, 0.1171875, 0.19921875, 0.234375]
        );
        // cv2.getGaussianKernel(5, 2.0) and (11, 0) (sigma 0.15 * 11 + 0.35 = 2.0).
        let k = gaussian_kernel(5, 2.0);
        assert!(
            (k[0] - 0.152_469_14).abs() < 1e-7 && (k[2] - 0.251_379_13).abs() < 1e-7,
            "{k:?}"
        );
        let k = gaussian_kernel(11, 0.0);
        assert!(
            (k.iter().sum::<f32>() - 1.0).abs() < 1e-6
                && (k[5] - gaussian_weights(11, 2.0)[5]).abs() < 1e-7,
            "{k:?}"
        );
    }

    #[test]
    fn gaussian_blur_matches_reference() {
        let mut rng = Rng::fresh("gaussian_blur_matches_reference");
        for shape in SHAPES {
            let x = input(&mut rng, &shape);
            // OpenCV's 5-tap table is the binomial 1 4 6 4 1; its 9-tap one 4 13 30 51 60 …
            let binomial5 = table(&[1.0, 4.0, 6.0, 4.0, 1.0]);
            let table9 = table(&[4.0, 13.0, 30.0, 51.0, 60.0, 51.0, 30.0, 13.0, 4.0]);
            for (attrs, ky, kx) in [
                (json!({}), binomial5.clone(), binomial5),
                (
                    json!({"ksize": [3, 7], "sigma": 1.3}),
                    gaussian_weights(3, 1.3),
                    gaussian_weights(7, 1.3),
                ),
                (
                    json!({"ksize": [5, 11], "sigma": 0.7}),
                    gaussian_weights(5, 0.7),
                    gaussian_weights(11, 0.7),
                ),
                (json!({"ksize": [9, 1]}), table9, vec![1.0]),
            ] {
                let got = run_op(
                    "gaussian_blur",
                    attrs.clone(),
                    &[],
                    std::slice::from_ref(&x),
                    1,
                )
                .unwrap();
                assert_close(
                    &format!("gaussian_blur {attrs} on {shape:?}"),
                    &got[0],
                    &gaussian_ref(&x, &ky, &kx),
                    1e-6,
                );
                // The four-pixel kernel takes W % 4 == 0 and kernels up to 9 wide.
                assert_x4(
                    "gaussian_blur",
                    &attrs,
                    &shape,
                    shape[3] % 4 == 0 && kx.len() <= 9,
                );
            }
        }
    }

    #[test]
    fn bilateral_filter_matches_reference() {
        assert_eq!(
            bilateral_taps(2, 2.0).len(),
            13,
            "OpenCV's d=5 window has 13 taps"
        );
        let mut rng = Rng::fresh("bilateral_filter_matches_reference");
        for shape in SHAPES {
            let x = input(&mut rng, &shape);
            for (d, sc, ss) in [(5, 1.5, 2.0), (3, 0.5, 1.0), (7, 4.0, 3.0)] {
                let attrs = json!({"diameter": d, "sigma_color": sc, "sigma_space": ss});
                let got = run_op(
                    "bilateral_filter",
                    attrs.clone(),
                    &[],
                    std::slice::from_ref(&x),
                    1,
                )
                .unwrap();
                assert_close(
                    &format!("bilateral_filter {attrs} on {shape:?}"),
                    &got[0],
                    &bilateral_ref(&x, d, sc, ss),
                    1e-6,
                );
            }
        }
    }

    #[test]
    fn filters_reject_bad_attributes_and_shapes() {
        let x = Tensor::zeros(vec![1, 1, 4, 4]);
        let bad = [
            ("median_blur", json!({"ksize": 7}), "3 or 5"),
            ("median_blur", json!({"ksize": 4}), "3 or 5"),
            ("median_blur", json!({"size": 5}), "unknown attribute"),
            ("gaussian_blur", json!({"ksize": [4, 5]}), "odd"),
            ("gaussian_blur", json!({"ksize": 0}), "at least 1"),
            ("gaussian_blur", json!({"sigma": -1.0}), "sigma"),
            ("gaussian_blur", json!({"sigma": "wide"}), "sigma"),
            ("bilateral_filter", json!({"diameter": 4}), "odd"),
            ("bilateral_filter", json!({"diameter": 1}), "odd"),
            (
                "bilateral_filter",
                json!({"sigma_color": 0.0}),
                "sigma_color",
            ),
            (
                "bilateral_filter",
                json!({"sigma_space": -2.0}),
                "sigma_space",
            ),
            (
                "bilateral_filter",
                json!({"sigma": 1.0}),
                "unknown attribute",
            ),
        ];
        for (op, attrs, want) in bad {
            let e = run_op(op, attrs.clone(), &[], std::slice::from_ref(&x), 1)
                .err()
                .unwrap_or_else(|| panic!("{op} {attrs} accepted"));
            assert!(
                e.to_string().contains(want),
                "{op} {attrs}: '{e}' does not mention '{want}'"
            );
        }
        let tall = Tensor::zeros(vec![1, 1, 65536, 1]);
        for op in ["median_blur", "gaussian_blur", "bilateral_filter", "dilate"] {
            let e = run_op(op, json!({}), &[], &[x.clone(), x.clone()], 1)
                .err()
                .unwrap_or_else(|| panic!("{op}: two inputs accepted"));
            assert!(e.to_string().contains("inputs"), "{op}: {e}");
            let e = run_op(op, json!({}), &[], std::slice::from_ref(&tall), 1)
                .err()
                .unwrap_or_else(|| panic!("{op}: 65536 rows accepted"));
            assert!(e.to_string().contains("65535 rows"), "{op}: {e}");
        }
    }
}
