//! Simulator throughput on one core: environment step (training drive model, random
//! actions) + rendering the camera frame, at 64×64 and 224×224 in both looks.
//! Prints steps/s (median and min over repeats) and the ratio to real time at 20 Hz,
//! both per wall-clock second and per second of this thread's CPU time (Linux
//! `/proc/thread-self/schedstat`), which stays meaningful on a loaded machine.
//!
//!   cargo bench -p omnidrive-sim --bench sim_steps            # procedural look
//!   OMNIDRIVE_ASSETS=../shared/discorl cargo bench -p omnidrive-sim --bench sim_steps
use std::time::Instant;

use omnidrive_sim::env_scene::scene_of;
use omnidrive_sim::rng::SimRng;
use omnidrive_sim::{Action, Env, EnvConfig, Look, RenderConfig, Renderer, Task};

/// Nanoseconds this thread has spent on a CPU (None where /proc is unavailable).
fn thread_cpu_ns() -> Option<u64> {
    let s = std::fs::read_to_string("/proc/thread-self/schedstat").ok()?;
    s.split_whitespace().next()?.parse().ok()
}

/// Returns (steps per wall second, steps per CPU second).
fn run(look: &Look, size: u32, steps: u32) -> (f64, f64) {
    let mut r = Renderer::new(look, RenderConfig::new(size, size)).expect("renderer");
    let mut frame = r.new_frame();
    let mut rng = SimRng::from_seed(3);
    let mut env = Env::new(EnvConfig::new(Task::Reach), 1).expect("env");
    let mut seed = 1;
    let cpu0 = thread_cpu_ns();
    let t = Instant::now();
    let mut checksum = 0u64;
    for _ in 0..steps {
        if env.is_done() {
            seed += 1;
            env = Env::new(EnvConfig::new(Task::Reach), seed).expect("env");
        }
        let a = Action::ALL[rng.below(4)];
        env.step(a).expect("step");
        r.render(&scene_of(&env, 1.0), &mut rng, &mut frame);
        checksum = checksum.wrapping_add(frame.data[frame.data.len() / 2] as u64);
    }
    let dt = t.elapsed().as_secs_f64();
    let cpu = match (cpu0, thread_cpu_ns()) {
        (Some(a), Some(b)) if b > a => (b - a) as f64 * 1e-9,
        _ => dt,
    };
    std::hint::black_box(checksum);
    (steps as f64 / dt, steps as f64 / cpu)
}

fn main() {
    let mut looks = vec![Look::procedural()];
    if let Ok(dir) = std::env::var("OMNIDRIVE_ASSETS") {
        match Look::from_dir(std::path::Path::new(&dir)) {
            Ok(l) => looks.push(l),
            Err(e) => eprintln!("skipping assets look: {e}"),
        }
    }
    let repeats = 7;
    println!(
        "{:<22} {:>5} {:>12} {:>12} {:>10} {:>12} {:>12} {:>10}",
        "look", "size", "wall med/s", "wall min/s", "x 20 Hz", "cpu med/s", "cpu min/s", "x 20 Hz"
    );
    for look in &looks {
        for (size, steps) in [(64u32, 20_000u32), (224, 4_000)] {
            run(look, size, steps / 10); // warm-up
            let r: Vec<(f64, f64)> = (0..repeats).map(|_| run(look, size, steps)).collect();
            let stats = |mut v: Vec<f64>| {
                v.sort_by(|a, b| a.total_cmp(b));
                (v[repeats / 2], v[0])
            };
            let (wm, wmin) = stats(r.iter().map(|x| x.0).collect());
            let (cm, cmin) = stats(r.iter().map(|x| x.1).collect());
            let name: String = look
                .name
                .chars()
                .rev()
                .take(22)
                .collect::<Vec<_>>()
                .into_iter()
                .rev()
                .collect();
            println!(
                "{:<22} {:>5} {:>12.0} {:>12.0} {:>10.0} {:>12.0} {:>12.0} {:>10.0}",
                name,
                size,
                wm,
                wmin,
                wm / 20.0,
                cm,
                cmin,
                cm / 20.0
            );
        }
    }
}
