//! Trajectory PNGs of HIL episodes (plotters): the arena box, the robot's true path per
//! episode (start ○, end ●) and the task object (target / chaser path).

use std::path::Path;

use plotters::prelude::*;

use super::episode::EpisodeResult;
use super::failure::{HilError, HilResult};

const COLOURS: [RGBColor; 6] = [BLUE, RED, GREEN, MAGENTA, CYAN, RGBColor(255, 140, 0)];

/// Writes one PNG with every episode in `eps` (one task) to `path`.
pub fn plot_trajectories(path: &Path, title: &str, eps: &[EpisodeResult]) -> HilResult<()> {
    let err = |e: &dyn std::fmt::Display| HilError::Setup(format!("plot {}: {e}", path.display()));
    let root = BitMapBackend::new(path, (640, 640)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(&e))?;
    let mut chart = crate::plot::arena_chart(&root, title).map_err(|e| err(&e))?;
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

/// The soak's PNG: end-to-end frame → `Fw_Action_Probs` latency histogram (left) and
/// the process's RSS over the run (right).
pub fn plot_soak(path: &Path, r: &super::soak::SoakReport) -> HilResult<()> {
    let err = |e: &dyn std::fmt::Display| HilError::Setup(format!("plot {}: {e}", path.display()));
    let root = BitMapBackend::new(path, (1100, 450)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(&e))?;
    let (left, right) = root.split_horizontally(560);
    // Latency histogram, 0.5 ms bins.
    let bin_us = 500u64;
    let max_us = r.e2e_us.iter().copied().max().unwrap_or(0).max(bin_us);
    let bins = (max_us / bin_us + 1) as usize;
    let mut counts = vec![0u32; bins];
    for &v in &r.e2e_us {
        counts[(v / bin_us) as usize] += 1;
    }
    let top = counts.iter().copied().max().unwrap_or(1).max(1);
    let p50 = r.e2e_quantile_us(0.5).unwrap_or(0) as f64 / 1000.0;
    let p99 = r.e2e_quantile_us(0.99).unwrap_or(0) as f64 / 1000.0;
    let mut chart = ChartBuilder::on(&left)
        .caption(
            format!("frame -> Fw_Action_Probs: p50 {p50:.2} ms, p99 {p99:.2} ms, max {:.2} ms", max_us as f64 / 1000.0),
            ("sans-serif", 16),
        )
        .margin(10)
        .x_label_area_size(35)
        .y_label_area_size(50)
        .build_cartesian_2d(0.0..(bins as f64 * bin_us as f64 / 1000.0), 0u32..(top + top / 10 + 1))
        .map_err(|e| err(&e))?;
    chart.configure_mesh().x_desc("latency (ms)").y_desc("frames").draw().map_err(|e| err(&e))?;
    chart
        .draw_series(counts.iter().enumerate().map(|(i, &c)| {
            let x0 = i as f64 * bin_us as f64 / 1000.0;
            Rectangle::new([(x0, 0), (x0 + bin_us as f64 / 1000.0, c)], BLUE.mix(0.7).filled())
        }))
        .map_err(|e| err(&e))?;
    // RSS over time.
    let (t_max, lo, hi) = r.rss_kib.iter().fold((1.0f64, u64::MAX, 0u64), |(t, lo, hi), &(s, k)| (t.max(s), lo.min(k), hi.max(k)));
    let (lo, hi) = if lo > hi { (0, 1) } else { (lo.saturating_sub(64), hi + 64) };
    let mut chart = ChartBuilder::on(&right)
        .caption(format!("RSS after warm-up: drift {:+} KiB over {:.0} s", r.rss_drift_kib(), r.wall_s), ("sans-serif", 16))
        .margin(10)
        .x_label_area_size(35)
        .y_label_area_size(70)
        .build_cartesian_2d(0.0..t_max, lo as f64..hi as f64)
        .map_err(|e| err(&e))?;
    chart.configure_mesh().x_desc("time (s)").y_desc("RSS (KiB)").draw().map_err(|e| err(&e))?;
    chart
        .draw_series(LineSeries::new(r.rss_kib.iter().map(|&(t, k)| (t, k as f64)), RED.stroke_width(2)))
        .map_err(|e| err(&e))?;
    root.present().map_err(|e| err(&e))?;
    Ok(())
}
