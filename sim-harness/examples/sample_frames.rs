//! Writes one sample frame per task in each look (procedural; and the original assets
//! if a folder is given): `cargo run -p omnidrive-sim --example sample_frames -- OUT [ASSETS]`.
use std::path::PathBuf;

use omnidrive_sim::env_scene::scene_of;
use omnidrive_sim::rng::SimRng;
use omnidrive_sim::{Env, EnvConfig, Look, RenderConfig, Renderer, Task};

fn main() -> anyhow::Result<()> {
    let mut args = std::env::args().skip(1);
    let out = PathBuf::from(args.next().unwrap_or_else(|| "docs/sim".into()));
    let assets = args.next().map(PathBuf::from);
    std::fs::create_dir_all(&out)?;
    let mut looks = vec![("procedural", Look::procedural())];
    if let Some(a) = &assets {
        looks.push(("assets", Look::from_dir(a)?));
    }
    for (name, look) in &looks {
        for size in [224u32, 64] {
            let mut r = Renderer::new(look, RenderConfig::new(size, size))?;
            for task in Task::PAPER {
                let env = Env::new(EnvConfig::new(task), 7)?;
                let scene = scene_of(&env, 1.0);
                let mut f = r.new_frame();
                r.render(&scene, &mut SimRng::from_seed(1), &mut f);
                let p = out.join(format!("{}_{}_{}.png", task.name(), name, size));
                f.to_image().save(&p)?;
                println!("{}", p.display());
            }
        }
    }
    Ok(())
}
