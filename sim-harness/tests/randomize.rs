//! Domain randomisation in datasets and held-out perturbations in evaluation: applied
//! (frames of the same state differ), seeded (same seed, same bytes), harmless to the
//! trajectory, and absent when switched off (the unrandomised frame is unchanged).
use std::path::{Path, PathBuf};

use omnidrive_sim::dataset::{DatasetConfig, write_dataset};
use omnidrive_sim::eval::{EvalPolicy, evaluate, evaluate_with_effects};
use omnidrive_sim::perturb::Perturbation;
use omnidrive_sim::randomize::Randomization;
use omnidrive_sim::render::{Distractor, DistractorShape, ImageEffects, Paint};
use omnidrive_sim::{Action, Env, EnvConfig, Image, Look, Point2, RenderConfig, Renderer, Scene, Task};

/// `../shared/discorl`, or `None` (and a failure under `CI=true`, where it must exist).
fn shared_assets() -> Option<PathBuf> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../shared/discorl");
    if dir.join("back_ground.jpg").exists() {
        return Some(dir);
    }
    assert!(
        std::env::var("CI").as_deref() != Ok("true"),
        "CI=true but {} is missing: the original-look checks cannot run",
        dir.display()
    );
    eprintln!("NOT RUN: {} is absent (original-look checks need it)", dir.display());
    None
}

/// A fresh temp folder for one test (removed when dropped).
struct TempDir(PathBuf);
impl TempDir {
    fn new(name: &str) -> TempDir {
        let d = std::env::temp_dir().join(format!("omnidrive-dr-{}-{name}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        TempDir(d)
    }
    fn path(&self) -> &Path {
        &self.0
    }
}
impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

fn record(look: &Look, dir: &Path, randomization: Option<Randomization>, episodes: u32) {
    let mut cfg = DatasetConfig::new(dir, Task::Reach, episodes, 40);
    cfg.render = RenderConfig::new(64, 64);
    cfg.randomization = randomization;
    write_dataset(&cfg, look, &mut |_, _| {}).unwrap();
}

fn frames(dir: &Path, episode: u32, n: u32) -> Vec<Vec<u8>> {
    (0..n)
        .map(|i| std::fs::read(dir.join(format!("record_{episode:03}/frame{i:06}.jpg"))).unwrap())
        .collect()
}

fn decoded(path: PathBuf) -> Vec<u8> {
    image::open(path).unwrap().to_rgb8().into_raw()
}

fn mean_abs(a: &[u8], b: &[u8]) -> f64 {
    a.iter().zip(b).map(|(x, y)| (*x as f64 - *y as f64).abs()).sum::<f64>() / a.len() as f64
}

#[test]
fn randomisation_changes_pixels_not_trajectories_and_is_seeded() {
    let tmp = TempDir::new("seeded");
    let look = Look::procedural();
    let (plain, plain2, dr, dr2) = (
        tmp.path().join("plain"),
        tmp.path().join("plain2"),
        tmp.path().join("dr"),
        tmp.path().join("dr2"),
    );
    record(&look, &plain, None, 3);
    record(&look, &plain2, None, 3);
    record(&look, &dr, Some(Randomization::STANDARD), 3);
    record(&look, &dr2, Some(Randomization::STANDARD), 3);
    // same seed: byte-identical, with and without randomisation
    for ep in 0..3 {
        assert_eq!(frames(&plain, ep, 20), frames(&plain2, ep, 20));
        assert_eq!(frames(&dr, ep, 20), frames(&dr2, ep, 20));
    }
    // same states and actions
    for f in ["preprocessed_data.npz", "ground_truth.npz"] {
        let a = std::fs::read(plain.join(f)).unwrap();
        let b = std::fs::read(dr.join(f)).unwrap();
        if f == "preprocessed_data.npz" {
            assert_eq!(a, b, "{f}: randomisation changed the trajectory");
        }
    }
    let gt = |d: &Path| -> ndarray::Array2<f64> {
        let mut z = ndarray_npy::NpzReader::new(std::fs::File::open(d.join("ground_truth.npz")).unwrap()).unwrap();
        z.by_name("ground_truth_states.npy").unwrap()
    };
    assert_eq!(gt(&plain), gt(&dr));
    // the frames of the same state differ, by more than JPEG noise
    let mut diffs = Vec::new();
    for ep in 0..3 {
        for i in [0u32, 50, 200] {
            let p = format!("record_{ep:03}/frame{i:06}.jpg");
            diffs.push(mean_abs(&decoded(plain.join(&p)), &decoded(dr.join(&p))));
        }
    }
    assert!(diffs.iter().all(|d| *d > 2.0), "mean abs differences {diffs:?}");
    // what was drawn is on record
    let r: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dr.join("randomization.json")).unwrap()).unwrap();
    assert_eq!(r["episodes"].as_array().unwrap().len(), 3);
    assert_eq!(r["ranges"]["brightness"][0].as_f64().unwrap(), 0.75);
    assert!(!plain.join("randomization.json").exists());
}

#[test]
fn the_unrandomised_renderer_is_unchanged_by_an_episode_of_randomisation() {
    let look = Look::procedural();
    let mut r = Renderer::new(&look, RenderConfig::new(64, 64)).unwrap();
    let scene = Scene {
        robot: Point2::new(0.2, -0.3),
        robot_yaw: 0.4,
        object: Point2::new(-0.4, 0.5),
        object_yaw: 0.1,
        object_kind: omnidrive_sim::MarkerKind::RedSquare,
        object_scale: 1.0,
    };
    let render = |r: &mut Renderer| {
        let mut f = r.new_frame();
        r.render(&scene, &mut omnidrive_sim::rng::SimRng::from_seed(3), &mut f);
        f
    };
    let before = render(&mut r);
    let shadow = Distractor {
        shape: DistractorShape::Ellipse,
        centre: Point2::new(0.0, 0.0),
        half_length: 0.3,
        half_width: 0.2,
        angle: 0.3,
        paint: Paint::Shadow(0.5),
        opacity: 1.0,
    };
    r.set_distractors(&[shadow]).unwrap();
    r.set_lab_noise_std(0.1).unwrap();
    let with = render(&mut r);
    // the shadow darkens the centre of the frame (the floor at the origin)
    let centre = |f: &Image| {
        let (cx, cy) = r.project(Point2::new(0.0, 0.0));
        let i = (cy as usize * 64 + cx as usize) * 3;
        f.data[i] as f64 + f.data[i + 1] as f64 + f.data[i + 2] as f64
    };
    assert!(centre(&with) < 0.75 * centre(&before), "{} vs {}", centre(&with), centre(&before));
    r.set_distractors(&[]).unwrap();
    r.set_lab_noise_std(0.03).unwrap();
    assert_eq!(render(&mut r), before, "restoring the floor must give the original frame back");
}

#[test]
fn the_original_look_is_mixed_with_the_procedural_one() {
    let Some(assets) = shared_assets() else { return };
    let look = Look::from_dir(&assets).unwrap();
    let tmp = TempDir::new("mix");
    let dir = tmp.path().join("mix");
    let mut cfg = DatasetConfig::new(&dir, Task::Reach, 16, 1000);
    cfg.render = RenderConfig::new(32, 32);
    cfg.randomization = Some(Randomization::STANDARD);
    cfg.short_episodes = true;
    write_dataset(&cfg, &look, &mut |_, _| {}).unwrap();
    let r: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("randomization.json")).unwrap()).unwrap();
    let looks: Vec<&str> = r["episodes"].as_array().unwrap().iter().map(|e| e["look"].as_str().unwrap()).collect();
    let procedural = looks.iter().filter(|l| **l == "procedural").count();
    // Binomial(16, 0.25): 1..=9 holds with probability > 0.99; the draw is seeded anyway
    assert!((1..=9).contains(&procedural), "{looks:?}");
}

/// Acts on the frame only: turns towards the brightest red blob (a crude image policy,
/// enough to show that image perturbations change the outcome while the oracle's does not).
struct RedSeeker;
impl EvalPolicy for RedSeeker {
    fn name(&self) -> String {
        "red seeker".into()
    }
    fn act(&mut self, f: &Image, _env: &Env) -> Result<Action, String> {
        let (mut best, mut at) = (i32::MIN, (0usize, 0usize));
        for y in 0..f.height as usize {
            for x in 0..f.width as usize {
                let i = (y * f.width as usize + x) * 3;
                let s = f.data[i] as i32 - (f.data[i + 1] as i32 + f.data[i + 2] as i32) / 2;
                if s > best {
                    best = s;
                    at = (x, y);
                }
            }
        }
        // image column grows with −x, row grows with +y (ceiling camera)
        let (dx, dy) = (f.width as f64 / 2.0 - at.0 as f64, at.1 as f64 - f.height as f64 / 2.0);
        Ok(if dx.abs() > dy.abs() {
            if dx > 0.0 { Action::Forward } else { Action::Backward }
        } else if dy > 0.0 {
            Action::Left
        } else {
            Action::Right
        })
    }
}

#[test]
fn perturbed_evaluations_replay_the_same_episodes_with_other_pixels() {
    let look = Look::procedural();
    let mut r = Renderer::new(&look, RenderConfig::new(32, 32)).unwrap();
    let cfg = EnvConfig { max_steps: 30, ..EnvConfig::new(Task::Reach) };
    let plain = evaluate(cfg, 3, 11, &mut r, &mut RedSeeker, |_, _| {}).unwrap();
    let none = evaluate_with_effects(cfg, 3, 11, &mut r, &ImageEffects::NONE, &mut RedSeeker, |_, _| {}).unwrap();
    assert_eq!(plain, none);
    let again = evaluate(cfg, 3, 11, &mut r, &mut RedSeeker, |_, _| {}).unwrap();
    assert_eq!(plain, again);
    for p in Perturbation::held_out() {
        let a = evaluate_with_effects(cfg, 3, 11, &mut r, &p.effects(), &mut RedSeeker, |_, _| {}).unwrap();
        let b = evaluate_with_effects(cfg, 3, 11, &mut r, &p.effects(), &mut RedSeeker, |_, _| {}).unwrap();
        assert_eq!(a, b, "{}: not reproducible", p.label());
        assert_eq!(a.episodes.len(), 3);
        assert_eq!(
            a.episodes.iter().map(|e| e.seed).collect::<Vec<_>>(),
            plain.episodes.iter().map(|e| e.seed).collect::<Vec<_>>()
        );
    }
}
