//! `depthc project`: a raw Velodyne scan → sparse depth PNG in camera 2 (the rules are in
//! `depthc::io::lidar`).

use depthc::io::calib::Calibration;
use depthc::io::depth::{write_depth_png, KITTI_DEPTH_SCALE};
use depthc::io::lidar::{project_scan, read_velodyne_bin};
use depthc::{Error, Result};
use std::path::{Path, PathBuf};

#[derive(clap::Args)]
pub struct ProjectArgs {
    /// Velodyne scan: little-endian float32 records (x, y, z, reflectance).
    scan: PathBuf,
    /// KITTI object calib/*.txt (P2, R0_rect, Tr_velo_to_cam), or with --calib-cam the raw
    /// calib_velo_to_cam.txt (R, T).
    #[arg(long)]
    calib: PathBuf,
    /// Raw calib_cam_to_cam.txt (R_rect_00, P_rect_02, S_rect_02).
    #[arg(long)]
    calib_cam: Option<PathBuf>,
    /// Image size WxH. Default: the size of image_2/<name>.png beside the calib/ folder, else
    /// S_rect_02 from the calibration, else 1242x375.
    #[arg(long, value_name = "WxH")]
    image_size: Option<String>,
    /// Output KITTI depth PNG (uint16, metres·256).
    #[arg(short = 'o', long)]
    output: PathBuf,
}

/// Parses `WxH` (e.g. `1242x375`).
pub fn parse_wxh(s: &str, what: &str) -> Result<(usize, usize)> {
    let bad = || Error::input(what, format!("'{s}' is not WxH (e.g. 1242x375)"));
    let (w, h) = s.split_once(['x', 'X']).ok_or_else(bad)?;
    let (w, h) = (
        w.trim().parse::<usize>().map_err(|_| bad())?,
        h.trim().parse::<usize>().map_err(|_| bad())?,
    );
    if w == 0 || h == 0 {
        return Err(bad());
    }
    if w > 1 << 15 || h > 1 << 15 || w * h > 1 << 26 {
        return Err(Error::input(
            what,
            format!("{w}x{h} is too large (at most 32768 a side and 2^26 pixels)"),
        ));
    }
    Ok((w, h))
}

/// `…/calib/NAME.txt` → `…/image_2/NAME.png` when it exists.
fn sibling_image(calib: &Path) -> Option<PathBuf> {
    let dir = calib.parent()?;
    let stem = calib.file_stem()?;
    let img = dir
        .parent()
        .unwrap_or(Path::new(""))
        .join("image_2")
        .join(stem)
        .with_extension("png");
    img.is_file().then_some(img)
}

pub fn main(args: ProjectArgs) -> Result<()> {
    let calib = Calibration::load(&args.calib, args.calib_cam.as_deref())?;
    let (w, h, from) = match (
        &args.image_size,
        sibling_image(&args.calib),
        calib.image_size,
    ) {
        (Some(s), _, _) => {
            let (w, h) = parse_wxh(s, "--image-size")?;
            (w, h, "--image-size".to_string())
        }
        (None, Some(img), _) => {
            let (w, h) = image::image_dimensions(&img).map_err(|e| Error::io(&img, e))?;
            (w as usize, h as usize, img.display().to_string())
        }
        (None, None, Some((w, h))) => (w, h, "S_rect_02".to_string()),
        (None, None, None) => (1242, 375, "default".to_string()),
    };
    let points = read_velodyne_bin(&args.scan)?;
    let (depth, stats) = project_scan(&points, &calib.projection(), w, h);
    write_depth_png(&args.output, &depth, KITTI_DEPTH_SCALE)?;
    println!(
        "wrote {} ({w}x{h} from {from}): {} points, {} in front of the camera, {} in the image, {} pixels with depth (density {:.2}%)",
        args.output.display(),
        stats.points,
        stats.in_front,
        stats.in_image,
        stats.pixels,
        100.0 * stats.density(w, h)
    );
    Ok(())
}
