//! `errors.png` of `aerograsp eval`: each object's centroid and axis errors over time (the
//! paper's Fig. 14), drawn with plotters. Labels use a system TrueType font (DejaVu or Liberation)
//! when one is installed; without one the curves and grid are drawn unlabelled.

use std::path::Path;

use aerograsp::{Error, Result};
use plotters::prelude::*;
use plotters::style::{register_font, FontStyle};

const FONTS: [&str; 4] = [
    "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/TTF/DejaVuSans.ttf",
    "/usr/share/fonts/truetype/liberation/LiberationSans-Regular.ttf",
    "/usr/share/fonts/liberation/LiberationSans-Regular.ttf",
];

/// Registers the first system font found as "sans-serif"; false when there is none.
fn font() -> bool {
    FONTS.iter().any(|p| {
        std::fs::read(p)
            .ok()
            .map(|bytes| {
                register_font(
                    "sans-serif",
                    FontStyle::Normal,
                    Box::leak(bytes.into_boxed_slice()),
                )
                .is_ok()
            })
            .unwrap_or(false)
    })
}

/// Encodes an RGB buffer of `size` as PNG and writes it atomically (a failed write leaves what
/// `path` held).
fn write_png(path: &Path, pixels: Vec<u8>, size: (u32, u32)) -> Result<()> {
    let img = image::RgbImage::from_raw(size.0, size.1, pixels)
        .ok_or_else(|| err(path, "the chart's buffer does not match its size"))?;
    let mut png = std::io::Cursor::new(Vec::new());
    img.write_to(&mut png, image::ImageFormat::Png)
        .map_err(|e| err(path, e))?;
    aerograsp::formats::write_atomic(path, &png.into_inner())
}

fn err(path: &Path, e: impl std::fmt::Display) -> Error {
    Error::io(path, std::io::Error::other(e.to_string()))
}

/// Draws the series' labels in a box (the charts' common legend).
fn legend<'a, X: Ranged, Y: Ranged>(
    chart: &mut ChartContext<'a, BitMapBackend<'a>, Cartesian2d<X, Y>>,
    path: &Path,
) -> Result<()> {
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .draw()
        .map_err(|e| err(path, e))
}

/// One true object's errors over time: its id, and per matched frame (time s, centroid error
/// m, axis error rad).
pub type ErrorSeries = (u32, Vec<(f64, f64, f64)>);

/// Draws `series` into `path`.
pub fn errors_png(path: &Path, series: &[ErrorSeries], radius: f64) -> Result<()> {
    let labels = font();
    let t_max = series
        .iter()
        .flat_map(|(_, s)| s.iter().map(|p| p.0))
        .fold(1.0_f64, f64::max);
    let a_max = series
        .iter()
        .flat_map(|(_, s)| s.iter().map(|p| p.2))
        .fold(0.1_f64, f64::max)
        .min(std::f64::consts::FRAC_PI_2);
    let mut pixels = vec![0u8; 900 * 700 * 3];
    {
        let root = BitMapBackend::with_buffer(&mut pixels, (900, 700)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| err(path, e))?;
        let panels = root.split_evenly((2, 1));
        for (k, panel) in panels.iter().enumerate() {
            let (y_max, caption) = if k == 0 {
                (radius, "centroid error [m]")
            } else {
                (a_max, "dominant-axis error [rad]")
            };
            let mut b = ChartBuilder::on(panel);
            b.margin(10);
            if labels {
                b.caption(caption, ("sans-serif", 18))
                    .x_label_area_size(30)
                    .y_label_area_size(55);
            }
            let mut chart = b
                .build_cartesian_2d(0.0..t_max, 0.0..y_max)
                .map_err(|e| err(path, e))?;
            let mut mesh = chart.configure_mesh();
            if labels {
                mesh.x_desc("time [s]");
            } else {
                mesh.disable_x_axis().disable_y_axis();
            }
            mesh.draw().map_err(|e| err(path, e))?;
            for (i, (id, s)) in series.iter().enumerate() {
                let colour = Palette99::pick(i).to_rgba();
                let pts = s
                    .iter()
                    .map(|p| (p.0, if k == 0 { p.1 } else { p.2.min(y_max) }));
                let drawn = chart
                    .draw_series(LineSeries::new(pts, colour.stroke_width(2)))
                    .map_err(|e| err(path, e))?;
                if labels {
                    drawn
                        .label(format!("object {id}"))
                        .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], colour));
                }
            }
            if labels && !series.is_empty() {
                legend(&mut chart, path)?;
            }
        }
        root.present().map_err(|e| err(path, e))?;
    }
    write_png(path, pixels, (900, 700))
}

/// The bar chart of `aerograsp bench --plot`: each stage's median time, one bar per backend.
pub fn stages_png(path: &Path, r: &crate::commands::bench::BenchResult) -> Result<()> {
    let labels = font();
    let names: Vec<String> = r
        .backends
        .first()
        .map(|b| {
            b.stages
                .iter()
                .map(|(n, _)| n.clone())
                .filter(|n| n != "total")
                .collect()
        })
        .unwrap_or_default();
    let median = |b: &crate::commands::bench::BackendResult, n: &str| {
        b.stages
            .iter()
            .find(|(m, _)| m == n)
            .map_or(0.0, |(_, s)| s.median_ms)
    };
    let y_max = r
        .backends
        .iter()
        .flat_map(|b| names.iter().map(move |n| median(b, n)))
        .fold(0.1_f64, f64::max)
        * 1.1;
    let groups = names.len().max(1);
    let bars = r.backends.len().max(1);
    let mut pixels = vec![0u8; 1000 * 500 * 3];
    {
        let root = BitMapBackend::with_buffer(&mut pixels, (1000, 500)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| err(path, e))?;
        let mut b = ChartBuilder::on(&root);
        b.margin(10);
        if labels {
            b.caption(
                format!("median stage time per frame [ms]: {}", r.input),
                ("sans-serif", 18),
            )
            .x_label_area_size(40)
            .y_label_area_size(55);
        }
        let mut chart = b
            .build_cartesian_2d(0.0..groups as f64, 0.0..y_max)
            .map_err(|e| err(path, e))?;
        let stage_at = |x: &f64| {
            let k = x.floor();
            if (x - k - 0.5).abs() < 1e-6 && k >= 0.0 {
                names.get(k as usize).cloned().unwrap_or_default()
            } else {
                String::new()
            }
        };
        let mut mesh = chart.configure_mesh();
        if labels {
            mesh.disable_x_mesh()
                .x_labels(groups * 2 + 1)
                .x_label_formatter(&stage_at);
        } else {
            mesh.disable_x_axis().disable_y_axis();
        }
        mesh.draw().map_err(|e| err(path, e))?;
        for (i, backend) in r.backends.iter().enumerate() {
            let colour = Palette99::pick(i).to_rgba();
            let w = 0.8 / bars as f64;
            let rects = names.iter().enumerate().map(|(k, n)| {
                let x0 = k as f64 + 0.1 + w * i as f64;
                Rectangle::new([(x0, 0.0), (x0 + w, median(backend, n))], colour.filled())
            });
            let drawn = chart.draw_series(rects).map_err(|e| err(path, e))?;
            if labels {
                drawn
                    .label(format!(
                        "{} ({:.1} frames/s)",
                        backend.description, backend.fps
                    ))
                    .legend(move |(x, y)| {
                        Rectangle::new([(x, y - 5), (x + 12, y + 5)], colour.filled())
                    });
            }
        }
        if labels && !r.backends.is_empty() {
            legend(&mut chart, path)?;
        }
        root.present().map_err(|e| err(path, e))?;
    }
    write_png(path, pixels, (1000, 500))
}
