//! PNGs people look at: the trajectory of an episode over the arena, and a strip of
//! sample camera frames.
use std::path::Path;

use plotters::prelude::*;

use crate::arena::{ARENA_MAX, ARENA_MIN, INIT_HALF};
use crate::error::{SimError, SimResult};
use crate::render::Image;
use crate::runner::EpisodeSummary;
use crate::task::{TC_RADIUS, Task};

/// The chart every arena plot draws on (episode trajectories here, HIL episodes in
/// `hil::report_png`): `title`, metres on both axes (±0.95 m), the arena's walls in black.
/// Errors come back as text, for each caller's own error type.
pub(crate) fn arena_chart<'a, 'b>(
    root: &'a DrawingArea<BitMapBackend<'b>, plotters::coord::Shift>,
    title: &str,
) -> Result<ChartContext<'a, BitMapBackend<'b>, Cartesian2d<plotters::coord::types::RangedCoordf64, plotters::coord::types::RangedCoordf64>>, String> {
    let e = |e: &dyn std::fmt::Display| e.to_string();
    let m = 0.95;
    let mut chart = ChartBuilder::on(root)
        .caption(title, ("sans-serif", 20))
        .margin(10)
        .x_label_area_size(30)
        .y_label_area_size(40)
        .build_cartesian_2d(-m..m, -m..m)
        .map_err(|x| e(&x))?;
    chart.configure_mesh().x_desc("x (m)").y_desc("y (m)").draw().map_err(|x| e(&x))?;
    let (a, b) = (ARENA_MIN, ARENA_MAX);
    let walls = vec![(a, a), (b, a), (b, b), (a, b), (a, a)];
    chart.draw_series(LineSeries::new(walls, BLACK.stroke_width(2))).map_err(|x| e(&x))?;
    Ok(chart)
}

fn perr(path: &Path, e: impl std::fmt::Display) -> SimError {
    SimError::Plot {
        path: path.into(),
        reason: e.to_string(),
    }
}

/// Draws the robot path (blue) and the task object's path (red; a single point
/// unless it is the TE chaser) over the arena box, the start box and, for TC, the
/// target circle.
pub fn trajectory_png(path: &Path, task: Task, ep: &EpisodeSummary) -> SimResult<()> {
    let root = BitMapBackend::new(path, (640, 640)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| perr(path, e))?;
    let title = format!(
        "{} seed {}: reward {:.1}, {} steps, {} bumps",
        task.name(),
        ep.seed,
        ep.total_reward,
        ep.steps,
        ep.bumps
    );
    let mut chart = arena_chart(&root, &title).map_err(|e| perr(path, e))?;
    let h = INIT_HALF;
    let start_box = vec![(-h, -h), (h, -h), (h, h), (-h, h), (-h, -h)];
    chart
        .draw_series(LineSeries::new(start_box, RGBColor(180, 180, 180)))
        .map_err(|e| perr(path, e))?;
    if task == Task::Circle {
        let circ: Vec<(f64, f64)> = (0..=100)
            .map(|i| {
                let a = i as f64 / 100.0 * std::f64::consts::TAU;
                (TC_RADIUS * a.cos(), TC_RADIUS * a.sin())
            })
            .collect();
        chart
            .draw_series(LineSeries::new(circ, RGBColor(120, 120, 255)))
            .map_err(|e| perr(path, e))?;
    }
    let robot: Vec<(f64, f64)> = ep.robot.iter().map(|p| (p.x, p.y)).collect();
    let object: Vec<(f64, f64)> = ep.object.iter().map(|p| (p.x, p.y)).collect();
    chart
        .draw_series(LineSeries::new(object.clone(), RED.stroke_width(2)))
        .map_err(|e| perr(path, e))?
        .label("task object")
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], RED));
    chart
        .draw_series(LineSeries::new(robot.clone(), BLUE.stroke_width(2)))
        .map_err(|e| perr(path, e))?
        .label("robot (reported)")
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLUE));
    if let (Some(s), Some(o)) = (robot.first(), object.first()) {
        chart
            .draw_series([
                Circle::new(*s, 6, BLUE.filled()),
                Circle::new(*o, 6, RED.filled()),
            ])
            .map_err(|e| perr(path, e))?;
    }
    chart
        .configure_series_labels()
        .border_style(BLACK)
        .background_style(WHITE.mix(0.8))
        .draw()
        .map_err(|e| perr(path, e))?;
    root.present().map_err(|e| perr(path, e))
}

/// Puts frames side by side (2 px gaps) into one PNG.
pub fn frame_strip_png(path: &Path, frames: &[Image]) -> SimResult<()> {
    let Some(first) = frames.first() else {
        return Err(perr(path, "no frames to draw"));
    };
    let (w, h) = (first.width, first.height);
    if frames.iter().any(|f| f.width != w || f.height != h) {
        return Err(SimError::ImageSize {
            what: "frame strip".into(),
            got_w: w,
            got_h: h,
            expected: "all frames the same size".into(),
        });
    }
    let gap = 2;
    let n = frames.len() as u32;
    let mut img =
        image::RgbImage::from_pixel(n * w + (n - 1) * gap, h, image::Rgb([255, 255, 255]));
    for (i, f) in frames.iter().enumerate() {
        let sub = f.to_image();
        image::imageops::overlay(&mut img, &sub, (i as u32 * (w + gap)) as i64, 0);
    }
    img.save(path).map_err(|e| perr(path, e))
}

/// Tiles equally sized frames into one image, `cols` per row, 4-px white gaps.
pub fn contact_sheet(frames: &[Image], cols: usize) -> image::RgbImage {
    let Some(first) = frames.first() else {
        return image::RgbImage::new(1, 1);
    };
    let (w, h) = (first.width, first.height);
    let cols = cols.clamp(1, frames.len());
    let rows = frames.len().div_ceil(cols) as u32;
    let gap = 4;
    let mut sheet = image::RgbImage::from_pixel(
        cols as u32 * (w + gap) - gap,
        rows * (h + gap) - gap,
        image::Rgb([255, 255, 255]),
    );
    for (i, f) in frames.iter().enumerate() {
        let (x0, y0) = ((i % cols) as u32 * (w + gap), (i / cols) as u32 * (h + gap));
        image::imageops::replace(&mut sheet, &f.to_image(), x0.into(), y0.into());
    }
    sheet
}
