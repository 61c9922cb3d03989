//! Trajectory PNGs of HIL episodes (plotters): the arena box, the robot's true path per
//! episode (start ○, end ●) and the task object (target / chaser path).

use std::path::Path;

use plotters::prelude::*;

use super::episode::EpisodeResult;
use super::error::{HilError, HilResult};
use crate::arena::{ARENA_MAX, ARENA_MIN};

const COLOURS: [RGBColor; 6] = [BLUE, RED, GREEN, MAGENTA, CYAN, RGBColor(255, 140, 0)];

/// Writes one PNG with every episode in `eps` (one task) to `path`.
pub fn plot_trajectories(path: &Path, title: &str, eps: &[EpisodeResult]) -> HilResult<()> {
    let err = |e: &dyn std::fmt::Display| HilError::Setup(format!("plot {}: {e}", path.display()));
    let root = BitMapBackend::new(path, (640, 640)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(&e))?;
    let m = 0.95;
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 20))
        .margin(10)
        .x_label_area_size(30)
        .y_label_area_size(40)
        .build_cartesian_2d(-m..m, -m..m)
        .map_err(|e| err(&e))?;
    chart.configure_mesh().x_desc("x (m)").y_desc("y (m)").draw().map_err(|e| err(&e))?;
    let (a, b) = (ARENA_MIN, ARENA_MAX);
    chart
        .draw_series(std::iter::once(PathElement::new(vec![(a, a), (b, a), (b, b), (a, b), (a, a)], BLACK)))
        .map_err(|e| err(&e))?;
    for (i, ep) in eps.iter().enumerate() {
        let c = COLOURS[i % COLOURS.len()];
        let pts: Vec<(f64, f64)> = ep.robot.iter().map(|p| (p.x, p.y)).collect();
        let obj: Vec<(f64, f64)> = ep.object.iter().map(|p| (p.x, p.y)).collect();
        chart
            .draw_series(LineSeries::new(pts.clone(), c.stroke_width(2)))
            .map_err(|e| err(&e))?
            .label(format!("seed {} reward {:.1}", ep.seed, ep.total_reward))
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 15, y)], c.stroke_width(2)));
        if let (Some(s), Some(e)) = (pts.first(), pts.last()) {
            chart.draw_series([Circle::new(*s, 5, c.stroke_width(2)), Circle::new(*e, 5, c.filled())]).map_err(|e| err(&e))?;
        }
        chart.draw_series(LineSeries::new(obj.clone(), c.mix(0.35).stroke_width(1))).map_err(|e| err(&e))?;
        if let Some(o) = obj.last() {
            chart.draw_series([Rectangle::new([(o.0 - 0.03, o.1 - 0.03), (o.0 + 0.03, o.1 + 0.03)], c.mix(0.6).filled())]).map_err(|e| err(&e))?;
        }
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .draw()
        .map_err(|e| err(&e))?;
    root.present().map_err(|e| err(&e))?;
    Ok(())
}
