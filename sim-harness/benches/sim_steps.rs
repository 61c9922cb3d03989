//! Simulator throughput on one core: environment step (training drive model, random
//! actions) + rendering the camera frame, at 64×64 and 224×224 in both looks.
//! Prints steps/s (median and min over repeats) and the ratio to real time at 20 Hz.
//!
//!   cargo bench -p omnidrive-sim --bench sim_steps            # procedural look
//!   OMNIDRIVE_ASSETS=../shared/discorl cargo bench -p omnidrive-sim --bench sim_steps
use std::time::Instant;

use omnidrive_sim::episode::scene_of;
use omnidrive_sim::rng::SimRng;
use omnidrive_sim::{Action, Env, EnvConfig, Look, RenderConfig, Renderer, Task};

fn run(look: &Look, size: u32, steps: u32) -> f64 {
    let mut r = Renderer::new(look, RenderConfig::new(size, size)).expect("renderer");
    let mut frame = r.new_frame();
    let mut rng = SimRng::from_seed(3);
    let mut env = Env::new(EnvConfig::new(Task::Reach), 1).expect("env");
    let mut seed = 1;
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
    std::hint::black_box(checksum);
    steps as f64 / dt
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
    println!("{:<28} {:>5} {:>14} {:>14} {:>12}", "look", "size", "median steps/s", "min steps/s", "x real time");
    for look in &looks {
        for (size, steps) in [(64u32, 20_000u32), (224, 4_000)] {
            run(look, size, steps / 10); // warm-up
            let mut v: Vec<f64> = (0..repeats).map(|_| run(look, size, steps)).collect();
            v.sort_by(|a, b| a.total_cmp(b));
            let median = v[repeats / 2];
            println!("{:<28} {:>5} {:>14.0} {:>14.0} {:>12.0}", look.name, size, median, v[0], median / 20.0);
        }
    }
}
