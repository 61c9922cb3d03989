//! Oracle teachers on 20 seeded episodes each with the training drive model.
use omnidrive_sim::runner::run_episode;
use omnidrive_sim::teacher::{Oracle, Selection};
use omnidrive_sim::{EnvConfig, EscapeVariant, Task};

fn mean_reward(task: Task) -> f64 {
    let mut t = Oracle::new(task);
    let total: f64 = (0..20u64)
        .map(|s| {
            run_episode(EnvConfig::new(task), 1000 + s, &mut t, Selection::Greedy)
                .unwrap()
                .total_reward
        })
        .sum();
    total / 20.0
}

#[test]
fn oracle_tr_mean_at_least_150() {
    let m = mean_reward(Task::Reach);
    println!("oracle TR mean reward over 20 episodes: {m:.1}");
    assert!(m >= 150.0, "TR mean {m}");
}

#[test]
fn oracle_tc_mean_at_least_1500() {
    let m = mean_reward(Task::Circle);
    println!("oracle TC mean reward over 20 episodes: {m:.1}");
    assert!(m >= 1500.0, "TC mean {m}");
}

#[test]
fn oracle_te_paper_mean_at_least_150() {
    let m = mean_reward(Task::Escape(EscapeVariant::Paper));
    println!("oracle TE (paper) mean reward over 20 episodes: {m:.1}");
    assert!(m >= 150.0, "TE mean {m}");
}

#[test]
fn oracle_te_late_is_mostly_positive() {
    // Not a DisCoRL target (the paper scores the ring variant); we only require that
    // the oracle spends clearly more than half of the time beyond 0.4 m.
    let m = mean_reward(Task::Escape(EscapeVariant::Late));
    println!("oracle TE (late) mean reward over 20 episodes: {m:.1}");
    assert!(m >= 100.0, "TE-late mean {m}");
}
