//! `omnidrive demo`: the bundled student drives the simulated robot through the firmware.
//!
//! ```text
//! cargo run --release -p omnidrive-host -- demo                 # in-process, lockstep
//! omnidrive demo --episodes 3 --seed 7 --out out/demo
//! omnidrive demo --can vcan0                                     # firmware binary as a child on SocketCAN
//! omnidrive demo --assets ../shared/discorl --episodes 20         # the original look (arena photo)
//! ```
//!
//! In-process (default) the firmware's own main loop (`Runner` + `ControlLoop` + model
//! policy + supervisor) sits on an in-process CAN bus with the HIL simulator (three
//! virtual ODrive axes, the physical robot, the task) in lockstep virtual time. With
//! `--can IFACE` the unchanged `omnidrive-firmware` binary runs as a child process on
//! that interface instead. Prints per-task rewards (TR/TC/TE), writes one trajectory PNG
//! per task.
//!
//! Policy: `models/student.odm` (or `--model`) runs in the firmware on rendered camera
//! frames. Without a student blob the task's oracle teacher drives through the firmware's
//! teleop path (same step motion, supervisor and CAN frames) and the output says so.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};
use omnidrive_sim::hil::camera_link::SocketCamera;
use omnidrive_sim::hil::episode::{Driver, EpisodeOptions, EpisodeResult, TickChecks, arm};
use omnidrive_sim::hil::firmware::app::open_transport;
use omnidrive_sim::hil::firmware::config::Config;
use omnidrive_sim::hil::firmware::model::{ModelPolicy, verify};
use omnidrive_sim::hil::link::{ExternalFirmware, in_process};
use omnidrive_sim::hil::model::placeholder_blob;
use omnidrive_sim::hil::report_png::plot_trajectories;
use omnidrive_sim::hil::session::{run_tasks, sim_for};
use omnidrive_sim::hil::{FirmwareSide, HilSim};
use omnidrive_sim::teacher::Selection;
use omnidrive_sim::{Image, Look, RenderConfig, Renderer, Task};

/// `omnidrive demo` arguments.
#[derive(Args, Debug, Clone)]
pub struct DemoArgs {
    /// Episodes per task.
    #[arg(long, default_value_t = 3)]
    pub episodes: usize,
    /// Base seed (episode i uses the same seed as `omnidrive eval`).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Agent steps per episode (default: the task's 251).
    #[arg(long)]
    pub steps: Option<u32>,
    /// Output directory for the trajectory PNGs.
    #[arg(long, default_value = "out/demo")]
    pub out: PathBuf,
    /// Run the firmware binary as a child on this SocketCAN interface (e.g. vcan0).
    #[arg(long)]
    pub can: Option<String>,
    /// The firmware binary for `--can` (default: next to this executable).
    #[arg(long)]
    pub firmware: Option<PathBuf>,
    /// Firmware configuration (robot geometry, timing, limits).
    #[arg(long, default_value = "config/firmware.hil.toml")]
    pub config: PathBuf,
    /// Student model blob.
    #[arg(long, default_value = "models/student.odm")]
    pub model: PathBuf,
    /// Tasks to run (TR, TC, TE).
    #[arg(long, value_delimiter = ',', default_value = "TR,TC,TE")]
    pub tasks: Vec<Task>,
    /// Render the camera frames in the original look: robotics-rl-srl's arena photo and
    /// markers from this folder (e.g. ../shared/discorl). Default: the procedural look.
    #[arg(long)]
    pub assets: Option<PathBuf>,
    /// Also write the per-task rewards as JSON.
    #[arg(long)]
    pub json: Option<PathBuf>,
}

/// What drives the robot.
pub enum PolicyChoice {
    /// A verified student blob.
    Student(Vec<u8>, PathBuf),
    /// No student: oracle over teleop, placeholder blob in the firmware.
    Oracle(Vec<u8>),
}

impl PolicyChoice {
    /// Picks the student at `model` if it exists and fits the camera, else the oracle.
    pub fn pick(model: &Path, cfg: &Config) -> Result<Self> {
        if model.exists() {
            let bytes = std::fs::read(model).with_context(|| format!("reading {}", model.display()))?;
            verify(&bytes, model, cfg.frames.width, cfg.frames.height)
                .with_context(|| format!("student {} does not verify", model.display()))?;
            return Ok(PolicyChoice::Student(bytes, model.into()));
        }
        Ok(PolicyChoice::Oracle(placeholder_blob()?))
    }
    /// The blob the firmware loads.
    pub fn blob(&self) -> &[u8] {
        match self {
            PolicyChoice::Student(b, _) | PolicyChoice::Oracle(b) => b,
        }
    }
    /// One line for the output.
    pub fn describe(&self, model: &Path) -> String {
        match self {
            PolicyChoice::Student(_, p) => format!("policy: bundled student {} (runs in the firmware on camera frames)", p.display()),
            PolicyChoice::Oracle(_) => format!(
                "policy: ORACLE FALLBACK — no student at {} yet; the task's oracle teacher drives through the \
                 firmware's teleop path (Fw_Teleop_Action), the firmware holds a placeholder model",
                model.display()
            ),
        }
    }
}

/// Loads the firmware config (paths relative to it).
pub fn load_config(path: &Path) -> Result<Config> {
    Config::load(path).with_context(|| format!("firmware config {}", path.display()))
}

/// Writes a config for the firmware child: `base` with interface, model and frame source.
pub fn child_config(base: &Path, dir: &Path, iface: &str, blob: &[u8], camera: bool) -> Result<PathBuf> {
    child_config_with(base, dir, iface, blob, camera, &[])
}

/// [`child_config`] with more `(section, key, value)` replacements.
pub fn child_config_with(
    base: &Path,
    dir: &Path,
    iface: &str,
    blob: &[u8],
    camera: bool,
    extra: &[(&str, &str, String)],
) -> Result<PathBuf> {
    let text = std::fs::read_to_string(base).with_context(|| format!("reading {}", base.display()))?;
    std::fs::create_dir_all(dir)?;
    let model = dir.join("model.odm");
    std::fs::write(&model, blob)?;
    let sock = dir.join("frames.sock");
    let q = |v: &str| format!("{v:?}");
    let mut keys = vec![
        ("can", "interface", q(iface)),
        ("clock", "mode", q("lockstep")),
        ("policy", "model", q(&model.display().to_string())),
        ("frames", "source", q(if camera { "socket" } else { "none" })),
        ("frames", "socket_path", q(&sock.display().to_string())),
    ];
    keys.extend(extra.iter().cloned());
    let text = set_keys(&text, &keys)
    .with_context(|| format!("adapting {}", base.display()))?;
    let p = dir.join("firmware.toml");
    std::fs::write(&p, text)?;
    Ok(p)
}

/// Replaces `key = value` lines in `[section]`s of a TOML text (keeps comments and
/// layout); every key must exist.
pub fn set_keys(text: &str, keys: &[(&str, &str, String)]) -> Result<String> {
    let mut section = String::new();
    let mut done = vec![false; keys.len()];
    let mut out = String::with_capacity(text.len());
    for line in text.lines() {
        let t = line.trim();
        if t.starts_with('[') && !t.starts_with("[[") {
            section = t.trim_matches(|c| c == '[' || c == ']').trim().to_string();
        }
        let mut replaced = false;
        for (i, (sect, key, val)) in keys.iter().enumerate() {
            if section == *sect && t.split('=').next().map(str::trim) == Some(key) && t.contains('=') {
                out.push_str(&format!("{key} = {val}\n"));
                done[i] = true;
                replaced = true;
                break;
            }
        }
        if !replaced {
            out.push_str(line);
            out.push('\n');
        }
    }
    if let Some(i) = done.iter().position(|d| !d) {
        bail!("key {}.{} not found", keys[i].0, keys[i].1);
    }
    Ok(out)
}

/// The firmware binary next to the running executable.
pub fn default_firmware_bin() -> Result<PathBuf> {
    let exe = std::env::current_exe()?;
    Ok(exe.with_file_name("omnidrive-firmware"))
}

fn progress(n: usize) -> ProgressBar {
    let pb = ProgressBar::new(n as u64);
    pb.set_style(
        ProgressStyle::with_template("{spinner} [{elapsed_precise}] {bar:30} {pos}/{len} episodes {msg}")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    pb
}

/// Runs the demo episodes on any simulator/firmware pair.
fn episodes<T: omnidrive_sim::hil::firmware::transport::Transport>(
    args: &DemoArgs,
    sim: &mut HilSim<T>,
    fw: &mut dyn FirmwareSide,
    driver: &mut Driver<'_>,
    checks: &mut TickChecks,
) -> Result<Vec<EpisodeResult>> {
    arm(sim, fw, 300)?;
    let pb = progress(args.tasks.len() * args.episodes);
    let opts = EpisodeOptions { max_steps: args.steps, ..EpisodeOptions::default() };
    let res = run_tasks(sim, fw, &args.tasks, args.episodes, args.seed, driver, &opts, checks, |r| {
        pb.set_message(format!("{} seed {} reward {:.1}", r.task, r.seed, r.total_reward));
        pb.inc(1);
    })?;
    pb.finish_and_clear();
    Ok(res)
}

/// `omnidrive demo`.
pub fn demo(args: &DemoArgs) -> Result<()> {
    let cfg = load_config(&args.config)?;
    let choice = PolicyChoice::pick(&args.model, &cfg)?;
    println!("{}", choice.describe(&args.model));
    let mut checks = TickChecks::default();
    let t0 = Instant::now();
    let look = match &args.assets {
        Some(dir) => Look::from_dir(dir).with_context(|| format!("--assets {}", dir.display()))?,
        None => Look::procedural(),
    };
    println!(
        "camera: {}",
        if args.assets.is_some() { format!("original look ({})", look.name) } else { "procedural look (--assets DIR for the original arena photo)".into() }
    );
    let mut renderer = Renderer::new(&look, RenderConfig::new(u32::from(cfg.frames.width), u32::from(cfg.frames.height)))?;
    let mut frame = Image { width: 0, height: 0, data: Vec::new() };
    let results = match &args.can {
        None => {
            println!("firmware: in-process (Runner + ControlLoop on an in-process CAN bus), lockstep virtual time");
            let (info, _) = verify(choice.blob(), Path::new("<demo>"), cfg.frames.width, cfg.frames.height)?;
            let policy = ModelPolicy::new(choice.blob()).map_err(|e| anyhow::anyhow!("model: {e:?}"))?;
            let mut rig = in_process(&cfg, policy, Some(info))?;
            let mut sim = sim_for(&cfg, rig.sim_bus)?;
            let mut cam = rig.camera;
            let mut driver = match choice {
                PolicyChoice::Student(..) => Driver::Camera { link: &mut cam, renderer: &mut renderer, frame: &mut frame },
                PolicyChoice::Oracle(_) => Driver::Oracle { selection: Selection::Greedy },
            };
            episodes(args, &mut sim, &mut rig.firmware, &mut driver, &mut checks)?
        }
        Some(iface) => {
            let bin = match &args.firmware {
                Some(b) => b.clone(),
                None => default_firmware_bin()?,
            };
            if !bin.exists() {
                bail!("firmware binary {} not found: cargo build --release -p omnidrive-firmware (or pass --firmware)", bin.display());
            }
            let camera = matches!(choice, PolicyChoice::Student(..));
            let dir = args.out.join("firmware");
            let conf = child_config(&args.config, &dir, iface, choice.blob(), camera)?;
            let bus = open_transport(iface, false)?;
            let mut sim = sim_for(&cfg, bus)?;
            println!("firmware: {} as a child on {iface} (lockstep on Fw_Time_Sync), CAN log {}", bin.display(), dir.join("can.log").display());
            let mut fw = ExternalFirmware::spawn(&bin, &conf, iface, Some(&dir.join("can.log")), Duration::from_millis(500))?;
            std::thread::sleep(Duration::from_millis(300));
            let mut sock;
            let mut driver = if camera {
                sock = SocketCamera::connect(&dir.join("frames.sock"), Duration::from_secs(10))?;
                Driver::Camera { link: &mut sock, renderer: &mut renderer, frame: &mut frame }
            } else {
                Driver::Oracle { selection: Selection::Greedy }
            };
            let r = episodes(args, &mut sim, &mut fw, &mut driver, &mut checks)?;
            let status = fw.terminate(Duration::from_secs(10))?;
            println!("firmware exit after SIGTERM: {status}");
            r
        }
    };
    let wall = t0.elapsed().as_secs_f64();
    report(args, &results, &checks, wall)
}

fn report(args: &DemoArgs, results: &[EpisodeResult], checks: &TickChecks, wall: f64) -> Result<()> {
    std::fs::create_dir_all(&args.out).with_context(|| format!("creating {}", args.out.display()))?;
    println!("\n{:<4} {:>9} {:>9} {:>9} {:>7} {:>6} {:>5}  episodes", "task", "mean", "min", "max", "steps", "bumps", "idle");
    let mut per_task = serde_json::Map::new();
    for &t in &args.tasks {
        let eps: Vec<EpisodeResult> = results.iter().filter(|r| r.task == t.name()).cloned().collect();
        if eps.is_empty() {
            continue;
        }
        let rs: Vec<f64> = eps.iter().map(|e| e.total_reward).collect();
        let mean = rs.iter().sum::<f64>() / rs.len() as f64;
        let min = rs.iter().cloned().fold(f64::INFINITY, f64::min);
        let max = rs.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
        let steps: u32 = eps.iter().map(|e| e.steps).sum();
        let bumps: u32 = eps.iter().map(|e| e.bumps).sum();
        let idle: u32 = eps.iter().map(|e| e.idle_steps).sum();
        println!("{:<4} {mean:>9.2} {min:>9.2} {max:>9.2} {steps:>7} {bumps:>6} {idle:>5}  {}", t.name(), eps.len());
        let std = (rs.iter().map(|r| (r - mean) * (r - mean)).sum::<f64>() / rs.len() as f64).sqrt();
        per_task.insert(
            t.name().into(),
            serde_json::json!({
                "episodes": eps.len(), "mean": mean, "std": std, "min": min, "max": max,
                "rewards": rs, "seeds": eps.iter().map(|e| e.seed).collect::<Vec<_>>(),
                "steps": steps, "bumps": bumps, "idle_steps": idle,
            }),
        );
        let png = args.out.join(format!("trajectories_{}.png", t.name()));
        plot_trajectories(&png, &format!("omnidrive demo: {} (HIL, firmware control loop)", t.name()), &eps)?;
        println!("     -> {}", png.display());
    }
    let vs = checks.ticks as f64 * 0.01;
    println!(
        "\n{} control ticks ({:.0} s virtual) in {:.2} s: {:.0} HIL ticks/s ({:.0}x real time); \
         {}/{} running ticks with 3 Set_Input_Vel; max |FK - command| {:.2e}; max tick {} us",
        checks.ticks,
        vs,
        wall,
        checks.ticks as f64 / wall,
        vs / wall,
        checks.three_setpoint_ticks,
        checks.running_ticks,
        checks.max_fk_error,
        checks.max_tick_wall_us
    );
    if let Some(p) = &args.json {
        let j = serde_json::json!({
            "model": args.model.display().to_string(),
            "look": args.assets.as_ref().map_or("procedural".to_string(), |d| format!("original ({})", d.display())),
            "firmware": args.can.as_ref().map_or("in-process".to_string(), |i| format!("omnidrive-firmware child on {i}")),
            "config": args.config.display().to_string(),
            "seed": args.seed,
            "steps_per_episode": args.steps,
            "tasks": per_task,
            "control_ticks": checks.ticks,
            "machine": crate::machine::describe(),
        });
        std::fs::write(p, serde_json::to_string_pretty(&j)?).with_context(|| format!("writing {}", p.display()))?;
    }
    let idle: u32 = results.iter().map(|e| e.idle_steps).sum();
    if idle > 0 {
        bail!("{idle} agent steps without any wheel motion: the firmware took no decision (check its frame source and mode)");
    }
    Ok(())
}
