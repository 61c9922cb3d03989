//! `omnidrive hil`: the HIL scenario runner.
//!
//! ```text
//! omnidrive hil                                   # in-process: all fault scenarios + TR/TC/TE episodes
//! omnidrive hil --scenarios deadman,host-estop --episodes 0
//! omnidrive hil --can vcan0 --tools               # firmware binary on SocketCAN; faults via can-utils/python-can
//! ```
//!
//! Every fault scenario arms the firmware, drives at 0.15 m/s, injects one fault and
//! measures in **virtual** milliseconds how long the firmware takes to command all three
//! wheels to a stop (bounds from the firmware config: deadman + 1 tick, 4 heartbeat periods
//! + 1 tick, 1 heartbeat period + 1 tick, 1 tick for e-stops and bus-off). Malformed and
//! flood traffic must *not* stop the robot. Then tasks × seeds episodes check the reward
//! range and the per-tick output (three `Set_Input_Vel` whose forward kinematics equal the
//! command). With `--can`, each scenario runs against a fresh `omnidrive-firmware` child
//! process and ends with SIGTERM, which must give zero setpoints, axes IDLE and exit 0.
//! Exit status 1 if any check fails.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use clap::Args;
use indicatif::ProgressBar;
use omnidrive_sim::Task;
use omnidrive_sim::hil::episode::{Driver, EpisodeOptions, EpisodeResult, TickChecks, arm};
use omnidrive_sim::hil::firmware::app::open_transport;
use omnidrive_sim::hil::firmware::config::Config;
use omnidrive_sim::hil::firmware::model::{ModelPolicy, verify};
use omnidrive_sim::hil::firmware::transport::Transport;
use omnidrive_sim::hil::link::{ExternalFirmware, in_process};
use omnidrive_sim::hil::scenario::{InProcessInjector, Injector, Scenario, ScenarioResult, malformed_frames, run_scenario};
use omnidrive_sim::hil::session::{bounds_for, run_tasks, sim_for};
use omnidrive_sim::hil::{HilResult, HilSim};
use omnidrive_sim::teacher::Selection;
use omnidrive_wheel_control::cansimple::AxisState;
use omnidrive_wheel_control::protocol::CanFrame;

use crate::cmd_demo::{PolicyChoice, child_config, child_config_with, default_firmware_bin, load_config};

/// `omnidrive hil` arguments.
#[derive(Args, Debug, Clone)]
pub struct HilArgs {
    /// Fault scenarios (comma list of deadman, heartbeat-loss, axis-error, foreign-estop,
    /// host-estop, estop-dlc1, estop-dlc8, estop-rtr, odrive-estop-dlc8, bus-off, malformed,
    /// flood, firmware-stall, sync-loss, no-sdo-answer, slow-node; or `all`, or `none`).
    #[arg(long, value_delimiter = ',', default_value = "all")]
    pub scenarios: Vec<String>,
    /// Tasks for the episode runs.
    #[arg(long, value_delimiter = ',', default_value = "TR,TC,TE")]
    pub tasks: Vec<Task>,
    /// Episodes per task (0: scenarios only).
    #[arg(long, default_value_t = 1)]
    pub episodes: usize,
    /// Base seed.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Agent steps per episode.
    #[arg(long, default_value_t = 60)]
    pub steps: u32,
    /// SocketCAN interface: run the firmware binary as a child there.
    #[arg(long)]
    pub can: Option<String>,
    /// Firmware binary for `--can` (default: next to this executable).
    #[arg(long)]
    pub firmware: Option<PathBuf>,
    /// With `--can`: inject faults with external tools (python-can e-stop, cansend error
    /// frame, cangen malformed/flood) instead of the simulator's own socket.
    #[arg(long)]
    pub tools: bool,
    /// Python with python-can for `--tools`.
    #[arg(long, default_value = ".venv/bin/python")]
    pub python: PathBuf,
    /// Firmware configuration.
    #[arg(long, default_value = "config/firmware.hil.toml")]
    pub config: PathBuf,
    /// Student model blob (oracle fallback when missing).
    #[arg(long, default_value = "models/student.odm")]
    pub model: PathBuf,
    /// Output directory (child configs, CAN logs).
    #[arg(long, default_value = "out/hil")]
    pub out: PathBuf,
    /// Real time each tick waits for the external firmware's Fw_Tick (or setpoints), ms.
    #[arg(long, default_value_t = 1000)]
    pub wait_ms: u64,
    /// Also write the scenario results as JSON (what docs/safety.md's table is made from:
    /// scripts/safety-table).
    #[arg(long)]
    pub json: Option<PathBuf>,
}

fn scenarios(args: &HilArgs) -> Result<Vec<Scenario>> {
    let mut v = Vec::new();
    for s in &args.scenarios {
        match s.as_str() {
            "all" => v.extend(Scenario::ALL),
            "none" => {}
            n => v.push(Scenario::from_name(n).with_context(|| {
                format!("unknown scenario {n:?}: use {}", Scenario::ALL.map(|s| s.name()).join(", "))
            })?),
        }
    }
    Ok(v)
}

/// Expected reward range of a 60..251-step oracle episode per task (sanity, not a score).
fn reward_ok(task: &str, r: &EpisodeResult) -> bool {
    match task {
        // Reaches the target and stays: positive, no more bumps than steps.
        "TR" => r.total_reward > 0.0,
        // Circles at ~0.6 m: positive (a bump costs 100).
        "TC" => r.total_reward > 0.0,
        // Escape: at least not caught all the time.
        _ => r.total_reward > -(r.steps as f64) * 0.5,
    }
}

/// The injector of `--can --tools`: real processes on the interface.
struct ToolInjector {
    iface: String,
    python: PathBuf,
    flood: Option<std::process::Child>,
    flood_n: u64,
}

fn run_tool(cmd: &mut Command) -> HilResult<()> {
    let st = cmd.status().map_err(|e| omnidrive_sim::hil::HilError::Setup(format!("{cmd:?}: {e}")))?;
    if !st.success() {
        return Err(omnidrive_sim::hil::HilError::Setup(format!("{cmd:?} failed: {st}")));
    }
    Ok(())
}

impl<T> Injector<T> for ToolInjector {
    fn foreign_estop(&mut self, _sim: &mut HilSim<T>, node: u8) -> HilResult<()> {
        run_tool(Command::new(&self.python).args(["tests/hil/foreign_estop.py", &self.iface, &node.to_string()]))
    }
    fn bus_off(&mut self, _sim: &mut HilSim<T>) -> HilResult<bool> {
        // CAN_ERR_FLAG | CAN_ERR_BUSOFF: cansend sends an error frame for an 8-digit id with bit 29.
        run_tool(Command::new("cansend").args([&self.iface, "20000040#0000000000000000"]))?;
        Ok(true)
    }
    fn malformed(&mut self, _sim: &mut HilSim<T>) -> HilResult<u32> {
        let i = self.iface.as_str();
        let runs: [&[&str]; 5] = [
            &[i, "-I", "021", "-L", "3", "-n", "20", "-g", "0"],       // heartbeat, wrong DLC
            &[i, "-e", "-I", "00000021", "-L", "8", "-n", "20", "-g", "0"], // extended id
            &[i, "-I", "0C1", "-L", "8", "-n", "20", "-g", "0"],       // unknown node 6
            &[i, "-R", "-I", "021", "-n", "20", "-g", "0"],            // RTR
            &[i, "-I", "11F", "-L", "8", "-n", "20", "-g", "0"],       // unknown firmware id
        ];
        for r in runs {
            run_tool(Command::new("cangen").args(r))?;
        }
        Ok(100)
    }
    fn start_flood(&mut self, _sim: &mut HilSim<T>) -> HilResult<()> {
        self.flood_n = 20_000;
        let c = Command::new("cangen")
            .args([self.iface.as_str(), "-I", "0E1", "-L", "8", "-g", "0", "-n", "20000"])
            .spawn()
            .map_err(|e| omnidrive_sim::hil::HilError::Setup(format!("cangen: {e}")))?;
        self.flood = Some(c);
        std::thread::sleep(Duration::from_millis(50));
        Ok(())
    }
    fn end_flood(&mut self) -> HilResult<u64> {
        if let Some(mut c) = self.flood.take() {
            let _ = c.wait();
        }
        Ok(self.flood_n)
    }
    fn raw(&mut self, _sim: &mut HilSim<T>, _frame: &CanFrame, text: &str) -> HilResult<()> {
        run_tool(Command::new("cansend").args([self.iface.as_str(), text]))
    }
}

/// The injector of `--can` without `--tools`: everything from the simulator's socket.
struct SocketInjector;

impl<T: Transport> Injector<T> for SocketInjector {
    fn foreign_estop(&mut self, sim: &mut HilSim<T>, node: u8) -> HilResult<()> {
        let n = omnidrive_wheel_control::cansimple::NodeId::new(node)
            .ok_or_else(|| omnidrive_sim::hil::HilError::Setup(format!("bad node {node}")))?;
        let f = omnidrive_wheel_control::cansimple::encode::<omnidrive_wheel_control::protocol::CanFrame>(
            n,
            &omnidrive_wheel_control::cansimple::Message::Estop,
        )
        .map_err(|e| omnidrive_sim::hil::HilError::Setup(format!("{e:?}")))?;
        sim.send_raw(&f)
    }
    fn bus_off(&mut self, _sim: &mut HilSim<T>) -> HilResult<bool> {
        Ok(false)
    }
    fn malformed(&mut self, sim: &mut HilSim<T>) -> HilResult<u32> {
        let fs = malformed_frames();
        for f in &fs {
            sim.send_raw(f)?;
        }
        Ok(fs.len() as u32)
    }
    fn start_flood(&mut self, sim: &mut HilSim<T>) -> HilResult<()> {
        for i in 0..500 {
            if let Some(f) = omnidrive_sim::hil::scenario::flood_frame(i) {
                sim.send_raw(&f)?;
            }
        }
        Ok(())
    }
    fn end_flood(&mut self) -> HilResult<u64> {
        Ok(500)
    }
    fn raw(&mut self, sim: &mut HilSim<T>, frame: &CanFrame, _text: &str) -> HilResult<()> {
        sim.send_raw(frame)
    }
}

fn print_scenario(r: &ScenarioResult) {
    let f = |v: Option<f64>| v.map_or("-".to_string(), |x| format!("{x:.0}"));
    println!(
        "  {:<15} stop {:>5} ms (bound {:>5} ms)  robot still {:>5} ms  state {:<9} latched {:<5} answered {}/{}  max tick {} us  {}",
        r.scenario.name(),
        f(r.stop_latency_ms),
        f(r.bound_ms),
        f(r.robot_still_ms),
        r.final_state.map_or("-".into(), |s| format!("{s:?}")),
        r.latched,
        r.ticks_answered,
        r.ticks_after,
        r.max_tick_wall_us,
        match &r.verdict {
            Ok(()) => "PASS".to_string(),
            Err(e) => format!("FAIL: {e}"),
        }
    );
    if let Some(h) = r.since_last_heartbeat_ms {
        println!("  {:<15} ({h:.0} ms after the silent node's last heartbeat)", "");
    }
    if let Some(w) = r.watchdog_on_bus_ms {
        println!("  {:<15} (WATCHDOG_TIMER_EXPIRED on the bus after {w:.0} ms)", "");
    }
    if let Some(w) = r.wall_stop_ms {
        println!("  {:<15} (stop {w:.0} ms of wall-clock time after the last Fw_Time_Sync)", "");
    }
    if let Some(a) = r.rearm_ms {
        println!("  {:<15} (re-armed in {a:.0} ms; the slow node queued at most {:?} requests)", "", r.max_queued_requests);
    }
    if let Some(f) = r.final_fault {
        if f.kind != omnidrive_wheel_control::protocol::firmware::FaultKind::None {
            println!("  {:<15} (fault {:?} node {})", "", f.kind, f.node);
        }
    }
}

/// `omnidrive hil`.
pub fn hil(args: &HilArgs) -> Result<()> {
    let cfg = load_config(&args.config)?;
    let choice = PolicyChoice::pick(&args.model, &cfg)?;
    println!("{}", choice.describe(&args.model));
    let list = scenarios(args)?;
    let bounds = bounds_for(&cfg);
    let mut failures = Vec::new();
    let mut checks = TickChecks::default();
    let mut results = Vec::new();
    let t0 = Instant::now();
    println!("fault scenarios ({}):", if args.can.is_some() { "firmware binary on SocketCAN" } else { "in-process firmware" });
    for &s in &list {
        let r = match &args.can {
            None => scenario_in_process(&cfg, &choice, s, &bounds, &mut checks)?,
            Some(iface) => scenario_external(args, iface, &choice, s, &bounds, &mut checks, &mut failures)?,
        };
        print_scenario(&r);
        if r.supported
            && let Err(e) = &r.verdict
        {
            failures.push(format!("{}: {e}", s.name()));
        }
        results.push(r);
    }
    if args.episodes > 0 {
        println!("episodes ({} steps, oracle-driven unless a student is bundled):", args.steps);
        let res = episodes(args, &cfg, &choice, &mut checks)?;
        for r in &res {
            let ok = reward_ok(r.task, r) && r.step_timeouts == 0 && r.idle_steps == 0;
            println!(
                "  {} seed {:>20}: reward {:>8.2} over {} steps, {} bumps, {} idle, {} step timeouts, {} ticks, odometry err {:.4} m  {}",
                r.task, r.seed, r.total_reward, r.steps, r.bumps, r.idle_steps, r.step_timeouts, r.ticks, r.max_odometry_error_m,
                if ok { "PASS" } else { "FAIL" }
            );
            if !ok {
                failures.push(format!(
                    "episode {} seed {}: reward {} / {} step timeouts / {} idle steps (no decision reached the wheels)",
                    r.task, r.seed, r.total_reward, r.step_timeouts, r.idle_steps
                ));
            }
        }
    }
    if let Some(p) = &args.json {
        write_json(p, args, &cfg, &results)?;
        println!("scenario results: {}", p.display());
    }
    let wall = t0.elapsed().as_secs_f64();
    println!(
        "per-tick checks: {}/{} running ticks with three Set_Input_Vel; max |FK(setpoints) - command| {:.2e} ({} compared); \
         max direction error {:.3}; tick wall mean {:.1} us max {} us",
        checks.three_setpoint_ticks, checks.running_ticks, checks.max_fk_error, checks.fk_compared,
        checks.max_direction_error, checks.mean_tick_wall_us(), checks.max_tick_wall_us
    );
    println!("HIL: {} ticks in {:.2} s = {:.0} steps/s ({:.1}x real time)", checks.ticks, wall, checks.ticks as f64 / wall, checks.ticks as f64 * 0.01 / wall);
    // In-process every running tick must carry exactly three setpoints. Across processes a
    // tick that followed an idle (short) wait may see its setpoints one tick late, so up
    // to 1 % of the ticks may carry 0 or 6: counted and bounded.
    let missing = checks.running_ticks - checks.three_setpoint_ticks;
    let allowed = if args.can.is_some() { checks.running_ticks / 100 } else { 0 };
    if missing > allowed {
        failures.push(format!("{missing} running ticks without exactly three Set_Input_Vel (allowed {allowed})"));
    }
    if checks.max_fk_error > 1e-4 {
        failures.push(format!("FK of the setpoints differs from the command by {}", checks.max_fk_error));
    }
    if checks.max_direction_error > 0.05 {
        failures.push(format!("step direction error {}", checks.max_direction_error));
    }
    if !failures.is_empty() {
        bail!("HIL failed:\n  {}", failures.join("\n  "));
    }
    println!("HIL: all checks passed");
    Ok(())
}

/// The sync timeout the sync-loss scenario gives the firmware: short in-process, a few
/// seconds across processes, where an emulated VM can pause for a second on its own.
const SYNC_LOSS_TIMEOUT_IN_PROCESS_MS: u32 = 200;
const SYNC_LOSS_TIMEOUT_EXTERNAL_MS: u32 = 3000;

/// The machine a run is on, in words (for the docs' tables).

fn write_json(path: &Path, args: &HilArgs, cfg: &Config, results: &[ScenarioResult]) -> Result<()> {
    use serde_json::json;
    let rows: Vec<_> = results
        .iter()
        .map(|r| {
            json!({
                "scenario": r.scenario.name(),
                "hazard": r.scenario.hazard(),
                "bound_ms": r.bound_ms,
                "stop_ms": r.stop_latency_ms,
                "robot_still_ms": r.robot_still_ms,
                "since_last_heartbeat_ms": r.since_last_heartbeat_ms,
                "watchdog_on_bus_ms": r.watchdog_on_bus_ms,
                "wall_stop_ms": r.wall_stop_ms,
                "rearm_ms": r.rearm_ms,
                "max_queued_requests": r.max_queued_requests,
                "final_state": r.final_state.map(|s| format!("{s:?}")),
                "final_fault": r.final_fault.map(|f| json!({"kind": format!("{:?}", f.kind), "node": f.node})),
                "latched": r.latched,
                "ticks_answered": r.ticks_answered,
                "ticks_after": r.ticks_after,
                "supported": r.supported,
                "verdict": match &r.verdict { Ok(()) => "PASS".to_string(), Err(e) => format!("FAIL: {e}") },
            })
        })
        .collect();
    let doc = json!({
        "where": match &args.can { Some(i) => format!("firmware binary on SocketCAN {i}"), None => "in-process firmware".into() },
        "machine": crate::machine::describe(),
        "config": {
            "control_period_ms": cfg.clock.control_period_ms,
            "deadman_ms": cfg.supervisor.deadman_ms,
            "heartbeat_period_ms": cfg.supervisor.heartbeat_period_ms,
            "arming_timeout_ms": cfg.supervisor.arming_timeout_ms,
            "odrive_watchdog_ms": cfg.supervisor.odrive_watchdog_ms,
            "sync_timeout_ms_in_sync_loss": if args.can.is_some() { SYNC_LOSS_TIMEOUT_EXTERNAL_MS } else { SYNC_LOSS_TIMEOUT_IN_PROCESS_MS },
        },
        "scenarios": rows,
    });
    if let Some(d) = path.parent() {
        std::fs::create_dir_all(d)?;
    }
    std::fs::write(path, serde_json::to_string_pretty(&doc)? + "\n").with_context(|| format!("writing {}", path.display()))?;
    Ok(())
}

fn scenario_in_process(cfg: &Config, choice: &PolicyChoice, s: Scenario, bounds: &omnidrive_sim::hil::scenario::Bounds, checks: &mut TickChecks) -> Result<ScenarioResult> {
    let mut cfg = cfg.clone();
    if s == Scenario::SyncLoss {
        cfg.clock.sync_timeout_ms = SYNC_LOSS_TIMEOUT_IN_PROCESS_MS;
    }
    let cfg = &cfg;
    let (info, _) = verify(choice.blob(), Path::new("<hil>"), cfg.frames.width, cfg.frames.height)?;
    let policy = ModelPolicy::new(choice.blob()).map_err(|e| anyhow::anyhow!("model: {e:?}"))?;
    let rig = in_process(cfg, policy, Some(info))?;
    let mut fw = rig.firmware;
    let mut inj = InProcessInjector::new(fw.bus.clone(), rig.foreign_bus);
    let mut sim = sim_for(cfg, rig.sim_bus)?;
    Ok(run_scenario(&mut sim, &mut fw, &mut inj, s, bounds, checks)?)
}

#[allow(clippy::too_many_arguments)]
fn scenario_external(
    args: &HilArgs,
    iface: &str,
    choice: &PolicyChoice,
    s: Scenario,
    bounds: &omnidrive_sim::hil::scenario::Bounds,
    checks: &mut TickChecks,
    failures: &mut Vec<String>,
) -> Result<ScenarioResult> {
    let cfg = load_config(&args.config)?;
    let bin = args.firmware.clone().map_or_else(default_firmware_bin, Ok)?;
    let dir = args.out.join(s.name());
    let sync_timeout_ms = if s == Scenario::SyncLoss { SYNC_LOSS_TIMEOUT_EXTERNAL_MS } else { cfg.clock.sync_timeout_ms };
    let conf = child_config_with(
        &args.config,
        &dir,
        iface,
        choice.blob(),
        false,
        &[("clock", "sync_timeout_ms", sync_timeout_ms.to_string())],
    )?;
    let log = dir.join("can.log");
    let bus = open_transport(iface, false)?;
    let mut sim = sim_for(&cfg, bus)?;
    let mut fw = ExternalFirmware::spawn(&bin, &conf, iface, Some(&log), Duration::from_millis(args.wait_ms))?
        .with_sync_timeout((sync_timeout_ms > 0).then(|| Duration::from_millis(u64::from(sync_timeout_ms))));
    std::thread::sleep(Duration::from_millis(200));
    let r = if args.tools {
        let mut inj = ToolInjector { iface: iface.into(), python: args.python.clone(), flood: None, flood_n: 0 };
        run_scenario(&mut sim, &mut fw, &mut inj, s, bounds, checks)?
    } else {
        run_scenario(&mut sim, &mut fw, &mut SocketInjector, s, bounds, checks)?
    };
    // SIGTERM: zero setpoints + IDLE on the bus, exit 0. First empty our receive queue
    // (a flood fills it), or the kernel drops the shutdown frames at our socket.
    while sim.bus.recv(Duration::ZERO)?.is_some() {}
    let status = fw.terminate(Duration::from_secs(20))?;
    // The shutdown frames may queue behind a flood: read until every axis is idle (or 10 s).
    let deadline = Instant::now() + Duration::from_secs(10);
    let all_idle = |sim: &HilSim<_>| (0..3).all(|i| sim.nodes.axis(i).state == AxisState::IDLE && sim.nodes.axis(i).setpoint == 0.0);
    while !all_idle(&sim)
        && let Some(ev) = sim.bus.recv(deadline.saturating_duration_since(Instant::now()))?
    {
        if let omnidrive_sim::hil::firmware::transport::RxEvent::Frame(f) = ev {
            let now = sim.now_us();
            sim.nodes.receive(now, &f, &mut |_| {});
        }
    }
    let idle = all_idle(&sim);
    println!("  {:<15} SIGTERM -> exit {status}, axes IDLE with zero setpoint: {idle}; log {}", "", log.display());
    if !status.success() || !idle {
        failures.push(format!("{}: SIGTERM gave exit {status}, axes idle {idle}", s.name()));
    }
    Ok(r)
}

fn episodes(args: &HilArgs, cfg: &Config, choice: &PolicyChoice, checks: &mut TickChecks) -> Result<Vec<EpisodeResult>> {
    let opts = EpisodeOptions { max_steps: Some(args.steps), ..EpisodeOptions::default() };
    let pb = ProgressBar::new((args.tasks.len() * args.episodes) as u64);
    let mut driver = Driver::Oracle { selection: Selection::Greedy };
    if matches!(choice, PolicyChoice::Student(..)) {
        println!("  (student bundled: episodes still oracle-driven here; `omnidrive demo` runs the student)");
    }
    let res = match &args.can {
        None => {
            let (info, _) = verify(choice.blob(), Path::new("<hil>"), cfg.frames.width, cfg.frames.height)?;
            let policy = ModelPolicy::new(choice.blob()).map_err(|e| anyhow::anyhow!("model: {e:?}"))?;
            let rig = in_process(cfg, policy, Some(info))?;
            let mut fw = rig.firmware;
            let mut sim = sim_for(cfg, rig.sim_bus)?;
            arm(&mut sim, &mut fw, 300)?;
            run_tasks(&mut sim, &mut fw, &args.tasks, args.episodes, args.seed, &mut driver, &opts, checks, |_| pb.inc(1))?
        }
        Some(iface) => {
            let bin = args.firmware.clone().map_or_else(default_firmware_bin, Ok)?;
            let dir = args.out.join("episodes");
            let conf = child_config(&args.config, &dir, iface, choice.blob(), false)?;
            let bus = open_transport(iface, false)?;
            let mut sim = sim_for(cfg, bus)?;
            let mut fw = ExternalFirmware::spawn(&bin, &conf, iface, Some(&dir.join("can.log")), Duration::from_millis(args.wait_ms))?;
            std::thread::sleep(Duration::from_millis(200));
            arm(&mut sim, &mut fw, 300)?;
            let r = run_tasks(&mut sim, &mut fw, &args.tasks, args.episodes, args.seed, &mut driver, &opts, checks, |_| pb.inc(1))?;
            let st = fw.terminate(Duration::from_secs(20))?;
            println!("  episodes firmware: SIGTERM -> exit {st}; short ticks {}", sim.stats().short_ticks);
            r
        }
    };
    pb.finish_and_clear();
    Ok(res)
}
