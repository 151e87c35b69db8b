//! `aerograsp match`.

use std::path::PathBuf;

use aerograsp::fallback::GrayImage;
use aerograsp::formats::image::load_gray;
use aerograsp::formats::Calibration;
use aerograsp::geometry::RectifiedStereo;
use aerograsp::stages::rectify::Rectifier;
use aerograsp::stages::{corners, stereo};
use aerograsp::{Engine, Result};
use clap::Args;

use crate::common::{emit, same_size, BackendArg, CornerArgs, MatchArgs};

/// Arguments of `match`.
#[derive(Args, Debug)]
pub struct MatchCommandArgs {
    /// Left image (each side at most 16384 px, at most 2^25 pixels).
    left: PathBuf,
    /// Right image.
    right: PathBuf,
    /// Middlebury 2014 `calib.txt` (rectified pair), or with --right-calib the left camera's
    /// Kalibr/EuRoC `sensor.yaml` (the pair is then rectified first).
    #[arg(long)]
    calib: PathBuf,
    /// The right camera's Kalibr/EuRoC `sensor.yaml`.
    #[arg(long)]
    right_calib: Option<PathBuf>,
    #[command(flatten)]
    matching: MatchArgs,
    #[command(flatten)]
    corners: CornerArgs,
    #[command(flatten)]
    backend: BackendArg,
}

/// Rectifies the pair when the calibration asks for it and returns the rectified pair and the
/// geometry to triangulate with.
fn prepare(
    engine: &Engine,
    calib: &Calibration,
    left: GrayImage,
    right: GrayImage,
) -> Result<(GrayImage, GrayImage, RectifiedStereo)> {
    match calib {
        Calibration::Rectified(r) => Ok((left, right, *r)),
        Calibration::Stereo(s) => {
            let rect = s.rectify()?;
            let (l, r) = Rectifier::new(engine, &rect)?.rectify_pair(&left, &right)?;
            Ok((l, r, rect.rectified))
        }
    }
}

/// Prints the triangulated matches as CSV `x,y,disparity,score,X,Y,Z`.
pub fn run(a: MatchCommandArgs) -> Result<()> {
    let calib = Calibration::load(&a.calib, a.right_calib.as_deref())?;
    let (l, r) = (load_gray(&a.left)?, load_gray(&a.right)?);
    same_size((&a.left, &l), (&a.right, &r))?;
    let calib_size = match &calib {
        Calibration::Rectified(c) => (c.width, c.height),
        Calibration::Stereo(s) => (s.left.width, s.left.height),
    };
    if calib_size != (0, 0) && calib_size != (l.width(), l.height()) {
        return Err(aerograsp::Error::file(
            &a.left,
            format!(
                "{}x{} pixels, but the calibration {} is for {}x{}",
                l.width(),
                l.height(),
                a.calib.display(),
                calib_size.0,
                calib_size.1
            ),
        ));
    }
    let mask = a.corners.mask((&a.left, &l))?;
    let mut engine = a.backend.engine()?;
    let (l, r, geometry) = prepare(&engine, &calib, l, r)?;
    let found = corners::detect(&mut engine, &l, mask.as_ref(), &a.corners.params())?;
    let matches =
        stereo::match_corners(&mut engine, &l, &r, &found, &a.matching.params(), &geometry)?;
    eprintln!(
        "aerograsp: {} corners, {} matches",
        found.len(),
        matches.len()
    );
    let header = std::iter::once("x,y,disparity,score,X,Y,Z".to_string());
    emit(header.chain(matches.iter().map(|m| {
        format!(
            "{},{},{:.4},{:.6},{:.6},{:.6},{:.6}",
            m.x, m.y, m.disparity, m.score, m.point[0], m.point[1], m.point[2]
        )
    })))
}
