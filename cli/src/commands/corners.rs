//! `aerograsp corners`.

use std::path::PathBuf;

use aerograsp::formats::image::load_gray;
use aerograsp::stages::corners;
use aerograsp::Result;
use clap::Args;

use crate::common::{emit, BackendArg, CornerArgs};

/// Arguments of `corners`.
#[derive(Args, Debug)]
pub struct CornersArgs {
    /// Image file (PNG, JPEG, PGM, …); colour is converted to grey as OpenCV does. Each side
    /// at most 16384 px and at most 2^25 pixels (e.g. 8192x4096), on both backends.
    image: PathBuf,
    #[command(flatten)]
    corners: CornerArgs,
    #[command(flatten)]
    backend: BackendArg,
}

/// Prints the corners as CSV `x,y,score`.
pub fn run(a: CornersArgs) -> Result<()> {
    let img = load_gray(&a.image)?;
    let mask = a.corners.mask((&a.image, &img))?;
    let params = a.corners.params();
    let mut engine = a.backend.engine()?;
    let list = corners::detect(&mut engine, &img, mask.as_ref(), &params)
        .map_err(|e| e.in_file(&a.image))?;
    let header = std::iter::once("x,y,score".to_string());
    emit(
        header.chain(
            list.iter()
                .map(|c| format!("{},{},{:.9e}", c.x, c.y, params.eigenvalue(c.score))),
        ),
    )
}
