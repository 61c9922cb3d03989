//! The forgetting matrix: mean ± std episode reward of every policy (student after each
//! stage, teacher) on every task, as JSON (read by `python -m omnidrive.distill bars`) and
//! as markdown tables (absolute rewards and % of the teacher's mean).
use std::collections::BTreeMap;

use omnidrive_sim::eval::EvalReport;
use serde_json::{Value, json};

/// One cell: a policy on a task.
#[derive(Debug, Clone, PartialEq)]
pub struct Cell {
    /// Mean episode reward.
    pub mean: f64,
    /// Population std-dev.
    pub std: f64,
    /// Episodes.
    pub episodes: usize,
    /// Per-episode rewards.
    pub rewards: Vec<f64>,
}

impl From<&EvalReport> for Cell {
    fn from(r: &EvalReport) -> Cell {
        Cell {
            mean: r.reward.mean,
            std: r.reward.std,
            episodes: r.reward.n,
            rewards: r.episodes.iter().map(|e| e.reward).collect(),
        }
    }
}

/// A row: one policy.
#[derive(Debug, Clone, PartialEq)]
pub struct Row {
    /// Shown name.
    pub name: String,
    /// Task name → result.
    pub results: BTreeMap<String, Cell>,
}

/// Rows × tasks; the teacher row, if any, is the reference for the % table.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Matrix {
    /// Column order.
    pub tasks: Vec<String>,
    /// Rows in order.
    pub rows: Vec<Row>,
    /// Index of the teacher row.
    pub teacher: Option<usize>,
    /// Free-form facts (seed, look, episodes) written into the JSON.
    pub meta: BTreeMap<String, Value>,
}

impl Matrix {
    /// An empty matrix over `tasks`.
    pub fn new(tasks: &[&str]) -> Matrix {
        Matrix {
            tasks: tasks.iter().map(|s| s.to_string()).collect(),
            ..Matrix::default()
        }
    }

    /// Adds (or extends) the row `name` with one task's report.
    pub fn put(&mut self, name: &str, task: &str, report: &EvalReport) {
        let i = match self.rows.iter().position(|r| r.name == name) {
            Some(i) => i,
            None => {
                self.rows.push(Row {
                    name: name.to_string(),
                    results: BTreeMap::new(),
                });
                self.rows.len() - 1
            }
        };
        self.rows[i]
            .results
            .insert(task.to_string(), Cell::from(report));
    }

    /// Marks `name` as the teacher row.
    pub fn set_teacher(&mut self, name: &str) {
        self.teacher = self.rows.iter().position(|r| r.name == name);
    }

    /// `row`'s mean on `task` as a fraction of the teacher's (None without a teacher, a
    /// result, or when the teacher's mean is not positive, where a ratio means nothing).
    pub fn ratio(&self, row: usize, task: &str) -> Option<f64> {
        let t = self.rows.get(self.teacher?)?.results.get(task)?.mean;
        let s = self.rows.get(row)?.results.get(task)?.mean;
        (t > 0.0).then(|| s / t)
    }

    /// The JSON form (`tasks`, `rows[{name, results{task: {mean, std, episodes, rewards}}}]`).
    pub fn to_json(&self) -> Value {
        let rows: Vec<Value> = self
            .rows
            .iter()
            .enumerate()
            .map(|(i, r)| {
                let results: serde_json::Map<String, Value> = r
                    .results
                    .iter()
                    .map(|(t, c)| {
                        let ratio = self.ratio(i, t);
                        (t.clone(), json!({"mean": c.mean, "std": c.std, "episodes": c.episodes, "rewards": c.rewards, "fraction_of_teacher": ratio}))
                    })
                    .collect();
                json!({"name": r.name, "is_teacher": Some(i) == self.teacher, "results": results})
            })
            .collect();
        json!({"tasks": self.tasks, "rows": rows, "meta": self.meta})
    }

    /// Markdown: the reward table, then (with a teacher) the % of teacher table.
    pub fn to_markdown(&self) -> String {
        let mut s = String::new();
        let header = |s: &mut String| {
            s.push_str("| policy |");
            for t in &self.tasks {
                s.push_str(&format!(" {t} |"));
            }
            s.push_str("\n|---|");
            for _ in &self.tasks {
                s.push_str("---:|");
            }
            s.push('\n');
        };
        header(&mut s);
        for r in &self.rows {
            s.push_str(&format!("| {} |", r.name));
            for t in &self.tasks {
                match r.results.get(t) {
                    Some(c) => s.push_str(&format!(" {:.1} ± {:.1} |", c.mean, c.std)),
                    None => s.push_str(" – |"),
                }
            }
            s.push('\n');
        }
        if self.teacher.is_some() {
            s.push_str("\n% of the teacher's mean reward:\n\n");
            header(&mut s);
            for (i, r) in self.rows.iter().enumerate() {
                s.push_str(&format!("| {} |", r.name));
                for t in &self.tasks {
                    match self.ratio(i, t) {
                        Some(x) => s.push_str(&format!(" {:.1} % |", 100.0 * x)),
                        None => s.push_str(" – |"),
                    }
                }
                s.push('\n');
            }
        }
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use omnidrive_sim::Task;
    use omnidrive_sim::eval::{EpisodeOutcome, summarize};

    fn report(rewards: &[f64]) -> EvalReport {
        EvalReport {
            task: Task::Reach,
            policy: "p".into(),
            seed: 0,
            episodes: rewards
                .iter()
                .map(|&r| EpisodeOutcome {
                    seed: 0,
                    reward: r,
                    steps: 251,
                    bumps: 0,
                })
                .collect(),
            reward: summarize(rewards).unwrap(),
        }
    }

    #[test]
    fn matrix_tables_ratios_and_json() {
        let mut m = Matrix::new(&["TR", "TC"]);
        m.put("student 1", "TR", &report(&[90.0, 110.0]));
        m.put("student 1", "TC", &report(&[-5.0, 5.0]));
        m.put("teacher", "TR", &report(&[200.0]));
        m.put("teacher", "TC", &report(&[1000.0, 3000.0]));
        m.set_teacher("teacher");
        assert_eq!(m.rows.len(), 2);
        assert_eq!(m.ratio(0, "TR"), Some(0.5));
        assert_eq!(m.ratio(0, "TC"), Some(0.0));
        let md = m.to_markdown();
        assert!(
            md.contains("| student 1 | 100.0 ± 10.0 | 0.0 ± 5.0 |"),
            "{md}"
        );
        assert!(md.contains("| student 1 | 50.0 % | 0.0 % |"), "{md}");
        assert!(
            md.contains("| teacher | 200.0 ± 0.0 | 2000.0 ± 1000.0 |"),
            "{md}"
        );
        let j = m.to_json();
        assert_eq!(j["rows"][0]["results"]["TR"]["mean"], 100.0);
        assert_eq!(j["rows"][0]["results"]["TR"]["fraction_of_teacher"], 0.5);
        assert_eq!(j["rows"][1]["is_teacher"], true);
        assert_eq!(j["tasks"][1], "TC");
    }

    #[test]
    fn no_ratio_without_positive_teacher_mean() {
        let mut m = Matrix::new(&["TE"]);
        m.put("s", "TE", &report(&[1.0]));
        assert_eq!(m.ratio(0, "TE"), None);
        m.put("t", "TE", &report(&[-3.0]));
        m.set_teacher("t");
        assert_eq!(m.ratio(0, "TE"), None);
        assert!(m.to_markdown().contains("| s | – |"));
    }
}
