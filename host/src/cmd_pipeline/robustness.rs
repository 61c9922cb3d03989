//! The robustness table: every policy on every task under every evaluation condition — the
//! original look, the procedural look, and the held-out camera perturbations
//! (`omnidrive_sim::perturb`) applied in the original look — as JSON, markdown and a PNG
//! (reward against perturbation strength, students and the teacher).
//!
//! Each condition is a forgetting [`Matrix`] of its own (rows: policies, the teacher row the
//! reference), so the tables read like the forgetting matrix. Every condition replays the
//! same seeded episodes (same starts, same scenes); only the pixels differ.
use std::path::Path;

use anyhow::{Context, Result};
use indicatif::{ProgressBar, ProgressStyle};
use omnidrive_sim::eval::{EvalPolicy, evaluate_with_effects};
use omnidrive_sim::perturb::{Perturbation, PerturbationKind};
use omnidrive_sim::render::ImageEffects;
use omnidrive_sim::{EnvConfig, Look, RenderConfig, Renderer, Task};
use plotters::prelude::*;
use serde_json::{Value, json};

use super::report::Matrix;

/// One evaluation condition.
#[derive(Debug, Clone, PartialEq)]
pub struct Condition {
    /// Which look (index into the looks given to [`run`]).
    pub look: usize,
    /// Name of that look ("original", "procedural").
    pub look_name: String,
    /// Held-out perturbation, if any.
    pub perturbation: Option<Perturbation>,
}

impl Condition {
    /// `original`, `procedural`, `original + shift=24`.
    pub fn label(&self) -> String {
        match &self.perturbation {
            None => self.look_name.clone(),
            Some(p) => format!("{} + {}", self.look_name, p.label()),
        }
    }
}

/// The standard conditions: each look unperturbed, then the twelve held-out perturbations
/// in the first look.
pub fn conditions(look_names: &[&str]) -> Vec<Condition> {
    let mut v: Vec<Condition> = look_names
        .iter()
        .enumerate()
        .map(|(i, n)| Condition { look: i, look_name: n.to_string(), perturbation: None })
        .collect();
    v.extend(Perturbation::held_out().into_iter().map(|p| Condition {
        look: 0,
        look_name: look_names[0].to_string(),
        perturbation: Some(p),
    }));
    v
}

/// A policy under test and how to build it for a task (teachers differ per task).
pub struct Entrant<'a> {
    /// Row name.
    pub name: String,
    /// Whether this is the reference row.
    pub is_teacher: bool,
    /// Builds the policy for a task.
    pub build: Box<dyn FnMut(Task) -> Result<Box<dyn EvalPolicy>> + 'a>,
}

/// Results: one matrix per condition.
pub struct Robustness {
    /// Conditions, in order.
    pub conditions: Vec<Condition>,
    /// Matrix of each condition.
    pub matrices: Vec<Matrix>,
    /// Facts written into the JSON (seed, episodes, size, machine).
    pub meta: serde_json::Map<String, Value>,
}

/// Evaluates every entrant on every task under every condition, `episodes` episodes each
/// from base seed `seed`, frames rendered at `size`×`size`.
pub fn run(
    entrants: &mut [Entrant<'_>],
    looks: &[(&str, &Look)],
    tasks: &[Task],
    episodes: usize,
    seed: u64,
    size: u32,
) -> Result<Robustness> {
    let names: Vec<&str> = looks.iter().map(|(n, _)| *n).collect();
    let conds = conditions(&names);
    let mut renderers = looks
        .iter()
        .map(|(_, l)| Renderer::new(l, RenderConfig::new(size, size)))
        .collect::<Result<Vec<_>, _>>()?;
    let total = (conds.len() * entrants.len() * tasks.len() * episodes) as u64;
    let pb = ProgressBar::new(total);
    pb.set_style(
        ProgressStyle::with_template("robustness [{bar:30}] {pos}/{len} episodes {msg} ({elapsed}, eta {eta})")
            .unwrap_or_else(|_| ProgressStyle::default_bar())
            .progress_chars("=> "),
    );
    let mut matrices = Vec::new();
    let task_names: Vec<&str> = tasks.iter().map(|t| t.name()).collect();
    for c in &conds {
        let mut m = Matrix::new(&task_names);
        let effects = c.perturbation.map_or(ImageEffects::NONE, |p| p.effects());
        for e in entrants.iter_mut() {
            for &task in tasks {
                let mut policy = (e.build)(task)?;
                pb.set_message(format!("{} · {} · {}", c.label(), e.name, task.name()));
                let r = evaluate_with_effects(
                    EnvConfig::new(task),
                    episodes,
                    seed,
                    &mut renderers[c.look],
                    &effects,
                    policy.as_mut(),
                    |_, _| pb.inc(1),
                )?;
                m.put(&e.name, task.name(), &r);
            }
            if e.is_teacher {
                m.set_teacher(&e.name);
            }
        }
        matrices.push(m);
    }
    pb.finish_and_clear();
    let mut meta = serde_json::Map::new();
    meta.insert("seed".into(), seed.into());
    meta.insert("episodes".into(), episodes.into());
    meta.insert("size".into(), size.into());
    meta.insert("machine".into(), crate::machine::describe().into());
    meta.insert(
        "episode_seeds".into(),
        "omnidrive_sim::eval::episode_seed(seed, 0..episodes), the same in every condition".into(),
    );
    Ok(Robustness { conditions: conds, matrices, meta })
}

/// Minimum fractions of the teacher's mean reward that the bundled student must reach.
pub const TARGET_ORIGINAL: f64 = 0.95;
/// … in the procedural look.
pub const TARGET_PROCEDURAL: f64 = 0.90;
/// … at the middle level of every held-out perturbation.
pub const TARGET_MIDDLE: f64 = 0.80;

impl Robustness {
    /// The target fraction of a condition (None for the mild and strong levels).
    pub fn target(c: &Condition) -> Option<f64> {
        match &c.perturbation {
            None if c.look_name == "procedural" => Some(TARGET_PROCEDURAL),
            None => Some(TARGET_ORIGINAL),
            Some(p) => (p.kind.levels()[1] == p.level).then_some(TARGET_MIDDLE),
        }
    }

    /// JSON: `conditions[{label, look, perturbation{kind, level, unit}, target, matrix}]`.
    pub fn to_json(&self) -> Value {
        let conds: Vec<Value> = self
            .conditions
            .iter()
            .zip(&self.matrices)
            .map(|(c, m)| {
                json!({
                    "label": c.label(),
                    "look": c.look_name,
                    "perturbation": c.perturbation.map(|p| json!({"kind": p.kind.name(), "level": p.level, "unit": p.kind.unit()})),
                    "target_fraction_of_teacher": Self::target(c),
                    "matrix": m.to_json(),
                })
            })
            .collect();
        json!({"conditions": conds, "meta": self.meta})
    }

    /// Markdown for one row (policy): condition × task, `mean ± std (min)`, the teacher's
    /// mean, the fraction, and whether the target is met.
    pub fn to_markdown(&self, row: &str) -> String {
        let tasks = self.matrices.first().map(|m| m.tasks.clone()).unwrap_or_default();
        let mut s = format!("| condition |");
        for t in &tasks {
            s.push_str(&format!(" {t} {row} | {t} teacher | {t} % |"));
        }
        s.push_str(" target |\n|---|");
        for _ in &tasks {
            s.push_str("---:|---:|---:|");
        }
        s.push_str("---|\n");
        for (c, m) in self.conditions.iter().zip(&self.matrices) {
            let Some(ri) = m.rows.iter().position(|r| r.name == row) else { continue };
            let target = Self::target(c);
            let mut met = true;
            s.push_str(&format!("| {} |", c.label()));
            for t in &tasks {
                let cell = m.rows[ri].results.get(t);
                let teacher = m.teacher.and_then(|i| m.rows[i].results.get(t));
                let ratio = m.ratio(ri, t);
                match cell {
                    Some(x) => {
                        let min = x.rewards.iter().copied().fold(f64::INFINITY, f64::min);
                        s.push_str(&format!(" {:.1} ± {:.1} (min {:.0}) |", x.mean, x.std, min));
                    }
                    None => s.push_str(" – |"),
                }
                match teacher {
                    Some(x) => s.push_str(&format!(" {:.1} |", x.mean)),
                    None => s.push_str(" – |"),
                }
                match ratio {
                    Some(r) => s.push_str(&format!(" {:.1} % |", 100.0 * r)),
                    None => s.push_str(" – |"),
                }
                if let Some(tg) = target {
                    met &= ratio.is_some_and(|r| r >= tg);
                }
            }
            match target {
                Some(tg) => s.push_str(&format!(" ≥ {:.0} %: {} |\n", 100.0 * tg, if met { "met" } else { "**missed**" })),
                None => s.push_str(" – |\n"),
            }
        }
        s
    }

    /// Whether `row` meets every target.
    pub fn meets_targets(&self, row: &str) -> bool {
        self.conditions.iter().zip(&self.matrices).all(|(c, m)| {
            let Some(tg) = Self::target(c) else { return true };
            let Some(ri) = m.rows.iter().position(|r| r.name == row) else { return false };
            m.tasks.iter().all(|t| m.ratio(ri, t).is_some_and(|r| r >= tg))
        })
    }

    /// Writes `robustness.json`, `robustness.md` (one table per non-teacher row) and
    /// `robustness.png` into `dir`.
    pub fn write(&self, dir: &Path) -> Result<()> {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
        let j = dir.join("robustness.json");
        std::fs::write(&j, serde_json::to_string_pretty(&self.to_json())?).with_context(|| format!("writing {}", j.display()))?;
        let mut md = String::new();
        if let Some(m) = self.matrices.first() {
            for (i, r) in m.rows.iter().enumerate() {
                if Some(i) == m.teacher {
                    continue;
                }
                md.push_str(&format!("### {}\n\n{}\n", r.name, self.to_markdown(&r.name)));
            }
        }
        std::fs::write(dir.join("robustness.md"), &md)?;
        self.plot(&dir.join("robustness.png"))?;
        Ok(())
    }

    /// Reward against perturbation strength: one panel per task (rows) and perturbation
    /// kind (columns), a line per policy, ±1 std as error bars; the unperturbed original
    /// look is the first point of every line.
    pub fn plot(&self, path: &Path) -> Result<()> {
        let Some(first) = self.matrices.first() else { return Ok(()) };
        let tasks = first.tasks.clone();
        let rows: Vec<String> = first.rows.iter().map(|r| r.name.clone()).collect();
        let root = BitMapBackend::new(path, (1600, 400 * tasks.len() as u32)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| anyhow::anyhow!("{e}"))?;
        let panels = root.split_evenly((tasks.len(), PerturbationKind::ALL.len()));
        let colours = [RGBColor(31, 119, 180), RGBColor(255, 127, 14), RGBColor(44, 160, 44), RGBColor(148, 103, 189), RGBColor(140, 86, 75)];
        for (ti, task) in tasks.iter().enumerate() {
            for (ki, kind) in PerturbationKind::ALL.iter().enumerate() {
                let area = &panels[ti * PerturbationKind::ALL.len() + ki];
                // (level, matrix) points: unperturbed original, then the three levels
                let mut pts: Vec<(f64, &Matrix)> = vec![(f64::from(kind.identity()), first)];
                for (c, m) in self.conditions.iter().zip(&self.matrices) {
                    if let Some(p) = c.perturbation
                        && p.kind == *kind
                    {
                        pts.push((f64::from(p.level), m));
                    }
                }
                let series: Vec<Vec<(f64, f64, f64)>> = rows
                    .iter()
                    .map(|name| {
                        pts.iter()
                            .filter_map(|(x, m)| {
                                let r = m.rows.iter().find(|r| &r.name == name)?;
                                let c = r.results.get(task)?;
                                Some((*x, c.mean, c.std))
                            })
                            .collect()
                    })
                    .collect();
                let ys = series.iter().flatten().flat_map(|(_, m, s)| [m - s, m + s]);
                let (lo, hi) = ys.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), y| (a.min(y), b.max(y)));
                let pad = ((hi - lo) * 0.08).max(1.0);
                let xs: Vec<f64> = pts.iter().map(|p| p.0).collect();
                let (x0, x1) = xs.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &x| (a.min(x), b.max(x)));
                let xpad = (x1 - x0) * 0.05;
                let mut chart = ChartBuilder::on(area)
                    .caption(format!("{task}: {} ({})", kind.name(), kind.unit()), ("sans-serif", 18))
                    .margin(8)
                    .x_label_area_size(28)
                    .y_label_area_size(50)
                    .build_cartesian_2d((x0 - xpad)..(x1 + xpad), (lo - pad)..(hi + pad))
                    .map_err(|e| anyhow::anyhow!("{e}"))?;
                chart.configure_mesh().y_desc("episode reward").draw().map_err(|e| anyhow::anyhow!("{e}"))?;
                for (si, (name, s)) in rows.iter().zip(&series).enumerate() {
                    let col = colours[si % colours.len()];
                    chart
                        .draw_series(LineSeries::new(s.iter().map(|p| (p.0, p.1)), col.stroke_width(2)))
                        .map_err(|e| anyhow::anyhow!("{e}"))?
                        .label(name.clone())
                        .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 16, y)], col.stroke_width(2)));
                    chart
                        .draw_series(s.iter().map(|p| ErrorBar::new_vertical(p.0, p.1 - p.2, p.1, p.1 + p.2, col.filled(), 6)))
                        .map_err(|e| anyhow::anyhow!("{e}"))?;
                }
                if ti == 0 && ki == 0 {
                    chart
                        .configure_series_labels()
                        .background_style(WHITE.mix(0.8))
                        .border_style(BLACK)
                        .position(SeriesLabelPosition::LowerLeft)
                        .draw()
                        .map_err(|e| anyhow::anyhow!("{e}"))?;
                }
            }
        }
        root.present().map_err(|e| anyhow::anyhow!("writing {}: {e}", path.display()))?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use omnidrive_sim::arena::Action;
    use omnidrive_sim::render::Image;
    use omnidrive_sim::Env;

    struct Constant(Action);
    impl EvalPolicy for Constant {
        fn name(&self) -> String {
            "constant".into()
        }
        fn act(&mut self, _f: &Image, _e: &Env) -> Result<Action, String> {
            Ok(self.0)
        }
    }

    #[test]
    fn fourteen_conditions_with_targets_and_files() {
        let look = Look::procedural();
        let mut entrants = vec![
            Entrant { name: "left".into(), is_teacher: false, build: Box::new(|_| Ok(Box::new(Constant(Action::Left)) as Box<dyn EvalPolicy>)) },
            Entrant { name: "teacher".into(), is_teacher: true, build: Box::new(|_| Ok(Box::new(Constant(Action::Forward)) as Box<dyn EvalPolicy>)) },
        ];
        let r = run(&mut entrants, &[("original", &look), ("procedural", &look)], &[Task::Circle], 1, 3, 16).unwrap();
        assert_eq!(r.conditions.len(), 14);
        let targets: Vec<Option<f64>> = r.conditions.iter().map(Robustness::target).collect();
        assert_eq!(targets.iter().filter(|t| **t == Some(TARGET_MIDDLE)).count(), 4);
        assert_eq!(targets[0], Some(TARGET_ORIGINAL));
        assert_eq!(targets[1], Some(TARGET_PROCEDURAL));
        let md = r.to_markdown("left");
        assert_eq!(md.lines().count(), 2 + 14, "{md}");
        assert!(md.contains("| original + shift=24 |"), "{md}");
        let dir = std::env::temp_dir().join(format!("omnidrive-robustness-{}", std::process::id()));
        r.write(&dir).unwrap();
        for f in ["robustness.json", "robustness.md", "robustness.png"] {
            assert!(std::fs::metadata(dir.join(f)).unwrap().len() > 0, "{f}");
        }
        let j: Value = serde_json::from_str(&std::fs::read_to_string(dir.join("robustness.json")).unwrap()).unwrap();
        assert_eq!(j["conditions"].as_array().unwrap().len(), 14);
        assert_eq!(j["conditions"][8]["perturbation"]["kind"], "shift");
        let _ = std::fs::remove_dir_all(&dir);
    }
}
