//! Rewards against hand-computed cases, noise switched off so positions are exact.
use omnidrive_sim::arena::{EPISODE_STEPS, Point2};
use omnidrive_sim::task::{RewardState, reward_circle, reward_escape, reward_reach};
use omnidrive_sim::{Action, Env, EnvConfig, EscapeVariant, NoiseConfig, SimError, Task};

fn exact(task: Task) -> EnvConfig {
    EnvConfig {
        noise: NoiseConfig::NONE,
        ..EnvConfig::new(task)
    }
}

fn close(a: f64, b: f64) -> bool {
    (a - b).abs() < 1e-9
}

#[test]
fn tr_reward_cases() {
    let t = Point2::new(0.3, 0.3);
    assert_eq!(reward_reach(Point2::new(0.3, 0.1001), t, false), 1.0); // 0.1999 < 0.2
    assert_eq!(reward_reach(Point2::new(0.5, 0.3), t, false), 0.0); // exactly 0.2 is not < 0.2
    assert_eq!(reward_reach(Point2::new(0.3, 0.09), t, false), 0.0);
    assert_eq!(reward_reach(Point2::new(0.3, 0.09), t, true), -1.0);
    assert_eq!(reward_reach(Point2::new(0.3, 0.2), t, true), 1.0); // reaching wins over bump
}

#[test]
fn tr_bump_in_env_refuses_move_and_scores_minus_one() {
    let mut env = Env::with_positions(
        exact(Task::Reach),
        1,
        Point2::new(0.8, 0.0),
        Point2::new(-0.5, -0.5),
    )
    .unwrap();
    let r = env.step(Action::Forward).unwrap(); // 0.8 + 0.1 = 0.9 > 0.85
    assert!(r.bumped);
    assert_eq!(r.reward, -1.0);
    assert_eq!(env.world().reported.pos, Point2::new(0.8, 0.0));
    let r = env.step(Action::Backward).unwrap();
    assert!(!r.bumped);
    assert!(close(env.world().reported.pos.x, 0.7));
    assert_eq!(r.reward, 0.0);
    // 0.75 + 0.1 = 0.85 is not strictly inside: bump (the original's `<` test)
    let mut env = Env::with_positions(
        exact(Task::Reach),
        1,
        Point2::new(0.0, 0.75),
        Point2::new(-0.5, -0.5),
    )
    .unwrap();
    assert!(env.step(Action::Left).unwrap().bumped);
}

#[test]
fn tc_reward_history_rule() {
    // On the circle, 9 steps not yet in history: unscaled 10·(1 − 0²) = 10.
    assert!(close(
        reward_circle(Point2::new(0.6125, 0.0), None, false),
        10.0
    ));
    // Off the circle by 0.1 m: 10·(1 − 0.01) = 9.9; scaled by a 0.5 m displacement.
    let p = Point2::new(0.7125, 0.0);
    assert!(close(reward_circle(p, None, false), 9.9));
    assert!(close(
        reward_circle(p, Some(Point2::new(0.7125, 0.5)), false),
        4.95
    ));
    assert!(close(
        reward_circle(p, Some(Point2::new(0.7125, 0.5)), true),
        4.95 - 100.0
    ));

    // Walking +y from (0.6125, −0.45): steps 1..9 are unscaled, step 10 is scaled by
    // ‖p₁₀ − p₁‖ = 0.9 m.
    let mut rs = RewardState::new();
    let task = Task::Circle;
    let mut p = Point2::new(0.6125, -0.45);
    for step in 1..=10 {
        p = p + Action::Left.delta();
        let r = rs.step(task, p, Point2::default(), false);
        let e = p.norm() - 0.6125;
        let unscaled = 10.0 * (1.0 - e * e);
        if step <= 9 {
            assert!(close(r, unscaled), "step {step}: {r} vs {unscaled}");
        } else {
            assert!(
                close(r, unscaled * 0.9),
                "step {step}: {r} vs {}",
                unscaled * 0.9
            );
        }
    }
}

#[test]
fn tc_bump_adds_minus_100_in_env() {
    let mut env = Env::with_positions(
        exact(Task::Circle),
        1,
        Point2::new(0.0, -0.8),
        Point2::default(),
    )
    .unwrap();
    let r = env.step(Action::Right).unwrap();
    assert!(r.bumped);
    let e = 0.8f64 - 0.6125;
    assert!(
        close(r.reward, 10.0 * (1.0 - e * e) - 100.0),
        "{}",
        r.reward
    );
}

#[test]
fn te_reward_both_variants() {
    let c = Point2::new(0.0, 0.0);
    let paper = EscapeVariant::Paper;
    assert_eq!(reward_escape(paper, Point2::new(0.29, 0.0), c, false), -1.0);
    assert_eq!(reward_escape(paper, Point2::new(0.30, 0.0), c, false), 1.0);
    assert_eq!(reward_escape(paper, Point2::new(0.59, 0.0), c, false), 1.0);
    assert_eq!(reward_escape(paper, Point2::new(0.60, 0.0), c, false), 0.0);
    assert_eq!(reward_escape(paper, Point2::new(0.45, 0.0), c, true), -1.0);
    let late = EscapeVariant::Late;
    assert_eq!(reward_escape(late, Point2::new(0.39, 0.0), c, false), -1.0);
    assert_eq!(reward_escape(late, Point2::new(0.40, 0.0), c, false), 1.0);
    assert_eq!(reward_escape(late, Point2::new(1.5, 0.0), c, false), 1.0);
    assert_eq!(reward_escape(late, Point2::new(1.5, 0.0), c, true), -1.0);
}

#[test]
fn te_chaser_steps_toward_robot_after_each_move() {
    let task = Task::Escape(EscapeVariant::Paper);
    let mut env =
        Env::with_positions(exact(task), 1, Point2::new(0.5, 0.0), Point2::new(0.0, 0.1)).unwrap();
    let r = env.step(Action::Forward).unwrap(); // robot → (0.6, 0); larger gap on x
    let ch = env.world().object;
    assert!(close(ch.x, 0.05) && close(ch.y, 0.1), "{ch:?}");
    // distance (0.55, −0.1) → 0.559 in [0.3, 0.6): +1
    assert_eq!(r.reward, 1.0);
}

#[test]
fn episodes_last_251_steps_and_refuse_more() {
    let mut env = Env::new(exact(Task::Reach), 3).unwrap();
    let mut n = 0;
    loop {
        let a = Action::ALL[n % 4];
        n += 1;
        if env.step(a).unwrap().done {
            break;
        }
    }
    assert_eq!(n as u32, EPISODE_STEPS);
    assert!(matches!(
        env.step(Action::Forward),
        Err(SimError::EpisodeOver(251))
    ));
}

#[test]
fn short_episodes_tc_stop_after_76_steps() {
    let cfg = EnvConfig {
        short_episodes: true,
        ..exact(Task::Circle)
    };
    let mut env = Env::new(cfg, 5).unwrap();
    let mut n = 0;
    while !env.step(Action::ALL[n % 4]).unwrap().done {
        n += 1;
    }
    assert_eq!(env.steps(), 76);
}

#[test]
fn short_episodes_tr_stop_after_15_contacts() {
    let cfg = EnvConfig {
        short_episodes: true,
        ..exact(Task::Reach)
    };
    let mut env =
        Env::with_positions(cfg, 5, Point2::new(0.0, 0.0), Point2::new(0.05, 0.0)).unwrap();
    let mut contacts = 0;
    loop {
        // oscillate ±x around the target: every step is a contact
        let a = if env.steps() % 2 == 0 {
            Action::Forward
        } else {
            Action::Backward
        };
        let r = env.step(a).unwrap();
        contacts += (r.reward == 1.0) as u32;
        if r.done {
            break;
        }
    }
    assert_eq!(env.steps(), 16, "ends on the step after the 15th contact");
    assert_eq!(contacts, 16);
}

#[test]
fn same_seed_same_episode_bit_for_bit() {
    let run = |seed| {
        let mut env = Env::new(EnvConfig::new(Task::Escape(EscapeVariant::Paper)), seed).unwrap();
        let mut v = Vec::new();
        for i in 0..60 {
            let r = env.step(Action::ALL[(i * 7 + 3) % 4]).unwrap();
            let w = env.world();
            v.push((
                w.reported.pos.x.to_bits(),
                w.reported.pos.y.to_bits(),
                w.reported.yaw.to_bits(),
                w.object.x.to_bits(),
                r.reward.to_bits(),
            ));
        }
        v
    };
    assert_eq!(run(42), run(42));
    assert_ne!(run(42), run(43));
}

#[test]
fn noise_is_not_accumulated() {
    // After 200 back-and-forth moves the commanded position is exact and the reported
    // one stays within a few sigma of it.
    let mut env = Env::with_positions(
        EnvConfig::new(Task::Reach),
        9,
        Point2::new(0.0, 0.0),
        Point2::new(0.6, 0.6),
    )
    .unwrap();
    for i in 0..200 {
        env.step(if i % 2 == 0 {
            Action::Left
        } else {
            Action::Right
        })
        .unwrap();
    }
    let w = env.world();
    assert!(w.commanded.pos.norm() < 1e-9, "{:?}", w.commanded.pos);
    assert!(w.reported.pos.dist(w.commanded.pos) < 0.06);
}

#[test]
fn bad_inputs_give_typed_errors() {
    assert!(matches!(
        "TX".parse::<Task>(),
        Err(SimError::UnknownTask(_))
    ));
    assert_eq!(
        "te-late".parse::<Task>().unwrap(),
        Task::Escape(EscapeVariant::Late)
    );
    let cfg = EnvConfig {
        max_steps: 0,
        ..EnvConfig::new(Task::Reach)
    };
    assert!(matches!(
        Env::new(cfg, 0),
        Err(SimError::OutOfRange {
            name: "max_steps",
            ..
        })
    ));
    let cfg = EnvConfig {
        noise: NoiseConfig {
            pos_std: f64::NAN,
            yaw_std: 0.0,
        },
        ..EnvConfig::new(Task::Reach)
    };
    assert!(matches!(Env::new(cfg, 0), Err(SimError::OutOfRange { .. })));
    let mut env = Env::new(EnvConfig::new(Task::Reach), 0).unwrap();
    assert!(matches!(
        env.step_continuous(0.2, 0.0),
        Err(SimError::OutOfRange { .. })
    ));
    assert!(matches!(Action::from_index(4), Err(SimError::BadAction(4))));
    assert!(
        Env::with_positions(
            EnvConfig::new(Task::Reach),
            0,
            Point2::new(2.0, 0.0),
            Point2::default()
        )
        .is_err()
    );
    let msg = SimError::UnknownTask("TX".into()).to_string();
    assert!(
        msg.contains("TR") && msg.contains("TC") && msg.contains("TE"),
        "{msg}"
    );
}
