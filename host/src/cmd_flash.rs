//! `omnidrive flash`: install firmware binary + model blob + config as one bundle on a
//! robot's root file system (a local directory, e.g. a mounted SD card, or over ssh).
//!
//! Layout under the target root: `opt/omnidrive/current/{omnidrive-firmware, model.odm,
//! firmware.toml, MANIFEST.sha256}` and the bundle before it in `opt/omnidrive/current.prev/`
//! (A/B fallback). The bundle is staged in `opt/omnidrive/.incoming/` on the same file
//! system, every file is fsynced, read back and checked (sha256 against the sources; the
//! model through the runtime's loader: CRC, version, header, one inference at the
//! config's camera size; the config through the firmware's validator, its `policy.model`
//! must name the bundled `model.odm`), and only then swapped in by rename. A bundle that
//! fails any check is removed and the installed one is untouched.

use std::fs::{self, File};
use std::io::Write;
use std::path::{Path, PathBuf};

use anyhow::Context;
use clap::Args;

mod arch;
use arch::Arch;
use omnidrive_firmware::config::{Config, Features};
use sha2::{Digest, Sha256};
use thiserror::Error;

/// Install directory, relative to the target root.
pub const INSTALL_DIR: &str = "opt/omnidrive";
/// The active bundle.
pub const CURRENT: &str = "current";
/// The previous bundle (A/B fallback).
pub const PREVIOUS: &str = "current.prev";
/// Staging directory (same file system, so the final rename is atomic).
pub const INCOMING: &str = ".incoming";
/// File names inside a bundle.
pub const FIRMWARE_FILE: &str = "omnidrive-firmware";
/// Model blob.
pub const MODEL_FILE: &str = "model.odm";
/// Firmware config.
pub const CONFIG_FILE: &str = "firmware.toml";
/// `sha256sum -c` compatible manifest.
pub const MANIFEST_FILE: &str = "MANIFEST.sha256";

/// Arguments of `omnidrive flash`.
#[derive(Args, Debug)]
#[command(after_help = "Examples:
  omnidrive flash --target-root /mnt/robot-sd --firmware target/release/omnidrive-firmware \\
      --model student.odm --config config/firmware.robot.toml
  omnidrive flash --ssh pi@robot.local --target-root / --firmware omnidrive-firmware \\
      --model student.odm --config firmware.toml --dry-run     # print the ssh/scp commands
  scripts/cross-build aarch64-unknown-linux-gnu               # a Raspberry Pi 4/5 or Jetson
  omnidrive flash --target aarch64-unknown-linux-gnu --ssh pi@robot.local --target-root / \\
      --model student.odm --config firmware.toml               # target/aarch64-…/release/omnidrive-firmware

The firmware's ELF machine is checked against the robot's (`uname -m` over ssh; the ELF of
<root>/bin/sh or another of its programs for a local root) and against --target; a mismatch
is refused before anything is copied.

Installs into <root>/opt/omnidrive/current (previous bundle kept in current.prev).")]
pub struct FlashArgs {
    /// Root of the robot's file system (local dir; with --ssh, the remote path).
    #[arg(long)]
    pub target_root: PathBuf,
    /// Install over ssh/scp to this `user@host` (the bundle is verified locally first).
    #[arg(long)]
    pub ssh: Option<String>,
    /// The firmware binary (`omnidrive-firmware`); default with --target:
    /// target/TRIPLE/release/omnidrive-firmware (scripts/cross-build TRIPLE).
    #[arg(long, required_unless_present = "target")]
    pub firmware: Option<PathBuf>,
    /// The robot's Rust target triple, e.g. aarch64-unknown-linux-gnu (Raspberry Pi 4/5,
    /// Jetson) or x86_64-unknown-linux-gnu: the firmware must be built for it.
    #[arg(long, value_name = "TRIPLE")]
    pub target: Option<String>,
    /// The model blob (.odm).
    #[arg(long)]
    pub model: PathBuf,
    /// The firmware config (TOML); its `policy.model` must be "model.odm".
    #[arg(long)]
    pub config: PathBuf,
    /// Print what would be done (for --ssh: the exact commands) and change nothing.
    #[arg(long)]
    pub dry_run: bool,
}

/// Why a bundle was refused.
#[derive(Debug, Error)]
pub enum FlashError {
    /// A source or target file could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// File.
        path: PathBuf,
        /// Cause.
        source: std::io::Error,
    },
    /// A staged file does not read back with the source's hash.
    #[error(
        "{file}: written copy has sha256 {got}, source has {expected} (disk or transfer fault)"
    )]
    HashMismatch {
        /// Bundle file name.
        file: String,
        /// Source hash.
        expected: String,
        /// Staged hash.
        got: String,
    },
    /// The model blob failed the runtime's checks.
    #[error("model refused, nothing installed: {0}")]
    Model(#[from] omnidrive_firmware::model::ModelError),
    /// The config failed the firmware's validation.
    #[error("config refused, nothing installed: {0}")]
    Config(#[from] omnidrive_firmware::config::ConfigError),
    /// The config points the firmware at some other model file.
    #[error(
        "config policy.model is {0:?}: set `model = \"model.odm\"` in [policy] so the firmware loads the bundled blob"
    )]
    ModelPath(PathBuf),
    /// The firmware file is not a Linux executable.
    #[error("{0}: not an ELF executable (give the omnidrive-firmware binary)")]
    NotElf(PathBuf),
    /// The firmware is built for another CPU than the robot's (or than --target).
    #[error(
        "{firmware} is an {built} binary but {robot} is {wanted}: nothing installed. Build it with \
         `scripts/cross-build {triple}` and flash with `--target {triple}`"
    )]
    ArchMismatch {
        /// The firmware binary.
        firmware: PathBuf,
        /// Its ELF machine.
        built: String,
        /// What the expectation comes from (the robot, its root, --target).
        robot: String,
        /// The expected architecture.
        wanted: String,
        /// A target triple for the expected architecture.
        triple: String,
    },
    /// `--target` names a triple whose CPU this tool does not know.
    #[error("--target {0}: unknown CPU (expected e.g. aarch64-unknown-linux-gnu or x86_64-unknown-linux-gnu)")]
    UnknownTarget(String),
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> FlashError + '_ {
    move |source| FlashError::Io {
        path: path.to_path_buf(),
        source,
    }
}

/// Lower-case hex sha256 of `bytes`.
pub fn sha256_hex(bytes: &[u8]) -> String {
    Sha256::digest(bytes)
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect()
}

/// What was installed.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Installed {
    /// The active bundle directory.
    pub current: PathBuf,
    /// Whether a previous bundle was kept as `current.prev`.
    pub kept_previous: bool,
    /// `(file, sha256)` of each bundled file.
    pub hashes: Vec<(String, String)>,
    /// CRC-32 of the model blob (what `Fw_Model_Info` will report).
    pub model_crc32: u32,
}

fn write_synced(path: &Path, bytes: &[u8], mode: u32) -> Result<(), FlashError> {
    use std::os::unix::fs::PermissionsExt;
    let mut f = File::create(path).map_err(io(path))?;
    f.write_all(bytes).map_err(io(path))?;
    f.set_permissions(fs::Permissions::from_mode(mode))
        .map_err(io(path))?;
    f.sync_all().map_err(io(path))
}

fn sync_dir(dir: &Path) -> Result<(), FlashError> {
    File::open(dir).and_then(|d| d.sync_all()).map_err(io(dir))
}

/// Writes and verifies a bundle in `stage` (created fresh). Returns the hashes and the
/// model CRC. Nothing outside `stage` is touched.
pub fn stage_bundle(
    stage: &Path,
    firmware: &Path,
    model: &Path,
    config: &Path,
) -> Result<(Vec<(String, String)>, u32), FlashError> {
    let fw = fs::read(firmware).map_err(io(firmware))?;
    if !fw.starts_with(b"\x7fELF") {
        return Err(FlashError::NotElf(firmware.to_path_buf()));
    }
    let blob = fs::read(model).map_err(io(model))?;
    let cfg_text = fs::read(config).map_err(io(config))?;
    if stage.exists() {
        fs::remove_dir_all(stage).map_err(io(stage))?;
    }
    fs::create_dir_all(stage).map_err(io(stage))?;
    let files: [(&str, &[u8], u32); 3] = [
        (FIRMWARE_FILE, &fw, 0o755),
        (MODEL_FILE, &blob, 0o644),
        (CONFIG_FILE, &cfg_text, 0o644),
    ];
    let mut hashes = Vec::new();
    let mut manifest = String::new();
    for (name, bytes, mode) in files {
        let p = stage.join(name);
        write_synced(&p, bytes, mode)?;
        let expected = sha256_hex(bytes);
        let got = sha256_hex(&fs::read(&p).map_err(io(&p))?);
        if got != expected {
            return Err(FlashError::HashMismatch {
                file: name.into(),
                expected,
                got,
            });
        }
        manifest.push_str(&format!("{expected}  {name}\n"));
        hashes.push((name.to_string(), expected));
    }
    write_synced(&stage.join(MANIFEST_FILE), manifest.as_bytes(), 0o644)?;
    // The staged config, read where the firmware will read it and validated for the
    // firmware being installed (its features, not this tool's: a cross-built robot
    // firmware may have the V4L2 camera this machine's build lacks, or the reverse).
    let cfg = Config::load_for(&stage.join(CONFIG_FILE), Features::of_binary(&fw))?;
    if cfg.policy.model != stage.join(MODEL_FILE) {
        return Err(FlashError::ModelPath(cfg.policy.model.clone()));
    }
    let staged_model = stage.join(MODEL_FILE);
    let staged = fs::read(&staged_model).map_err(io(&staged_model))?;
    let (info, _) = omnidrive_firmware::model::verify(
        &staged,
        &staged_model,
        cfg.frames.width,
        cfg.frames.height,
    )?;
    sync_dir(stage)?;
    Ok((hashes, info.blob_crc32))
}

/// Exchanges two directory entries atomically (`renameat2(RENAME_EXCHANGE)`); `false`
/// if the file system does not support it.
fn exchange(a: &Path, b: &Path) -> bool {
    use std::ffi::CString;
    use std::os::unix::ffi::OsStrExt;
    let (Ok(ca), Ok(cb)) = (
        CString::new(a.as_os_str().as_bytes()),
        CString::new(b.as_os_str().as_bytes()),
    ) else {
        return false;
    };
    // SAFETY: both paths are valid NUL-terminated strings for the duration of the call.
    let r = unsafe {
        libc::renameat2(
            libc::AT_FDCWD,
            ca.as_ptr(),
            libc::AT_FDCWD,
            cb.as_ptr(),
            libc::RENAME_EXCHANGE,
        )
    };
    r == 0
}

/// Stages, verifies and installs into `<root>/opt/omnidrive` (see the module docs).
pub fn install_local(
    root: &Path,
    firmware: &Path,
    model: &Path,
    config: &Path,
) -> Result<Installed, FlashError> {
    let dir = root.join(INSTALL_DIR);
    fs::create_dir_all(&dir).map_err(io(&dir))?;
    let stage = dir.join(INCOMING);
    let (hashes, model_crc32) = match stage_bundle(&stage, firmware, model, config) {
        Ok(x) => x,
        Err(e) => {
            let _ = fs::remove_dir_all(&stage);
            return Err(e);
        }
    };
    let current = dir.join(CURRENT);
    let prev = dir.join(PREVIOUS);
    let kept_previous = current.exists();
    if kept_previous {
        if exchange(&stage, &current) {
            // `stage` now holds the old bundle: it becomes the previous one.
            if prev.exists() {
                fs::remove_dir_all(&prev).map_err(io(&prev))?;
            }
            fs::rename(&stage, &prev).map_err(io(&prev))?;
        } else {
            if prev.exists() {
                fs::remove_dir_all(&prev).map_err(io(&prev))?;
            }
            fs::rename(&current, &prev).map_err(io(&current))?;
            fs::rename(&stage, &current).map_err(io(&current))?;
        }
    } else {
        fs::rename(&stage, &current).map_err(io(&current))?;
    }
    sync_dir(&dir)?;
    Ok(Installed {
        current,
        kept_previous,
        hashes,
        model_crc32,
    })
}

fn shell_quote(s: &str) -> String {
    format!("'{}'", s.replace('\'', r"'\''"))
}

/// The commands an ssh install runs, in order (each a program and its arguments), for
/// a bundle staged locally in `local_stage`.
pub fn ssh_commands(dest: &str, root: &Path, local_stage: &Path) -> Vec<Vec<String>> {
    let dir = root.join(INSTALL_DIR);
    let d = shell_quote(&dir.to_string_lossy());
    let remote_stage = dir.join(INCOMING);
    let mut scp = vec!["scp".to_string(), "-q".to_string(), "-p".to_string()];
    for f in [FIRMWARE_FILE, MODEL_FILE, CONFIG_FILE, MANIFEST_FILE] {
        scp.push(local_stage.join(f).to_string_lossy().into_owned());
    }
    scp.push(format!("{dest}:{}/", remote_stage.to_string_lossy()));
    vec![
        vec![
            "ssh".into(),
            dest.into(),
            format!("rm -rf {d}/{INCOMING} && mkdir -p {d}/{INCOMING}"),
        ],
        scp,
        vec![
            "ssh".into(),
            dest.into(),
            format!(
                "cd {d}/{INCOMING} && sha256sum -c --quiet {MANIFEST_FILE} && sync && cd {d} && \
                 rm -rf {PREVIOUS} && {{ [ ! -e {CURRENT} ] || mv {CURRENT} {PREVIOUS}; }} && \
                 mv {INCOMING} {CURRENT} && sync"
            ),
        ],
    ]
}

/// The firmware to install: `--firmware`, or the one `scripts/cross-build TRIPLE` made for
/// `--target TRIPLE`.
fn firmware_path(a: &FlashArgs) -> anyhow::Result<PathBuf> {
    if let Some(p) = &a.firmware {
        return Ok(p.clone());
    }
    let triple = a.target.as_deref().context("give --firmware or --target")?;
    let dir = std::env::var_os("CARGO_TARGET_DIR").map_or_else(|| PathBuf::from("target"), PathBuf::from);
    let p = dir.join(triple).join("release").join(FIRMWARE_FILE);
    anyhow::ensure!(
        p.is_file(),
        "{}: no firmware built for {triple}; run `scripts/cross-build {triple}` or give --firmware",
        p.display()
    );
    Ok(p)
}

/// Refuses a firmware built for another CPU than `--target` or the robot (its `uname -m`
/// over ssh, or its root's own programs); prints what was compared.
fn check_arch(a: &FlashArgs, firmware: &Path) -> anyhow::Result<()> {
    let bytes = fs::read(firmware).map_err(io(firmware))?;
    let built = Arch::of_elf(&bytes).ok_or_else(|| FlashError::NotElf(firmware.to_path_buf()))?;
    let mismatch = |robot: String, wanted: Arch| FlashError::ArchMismatch {
        firmware: firmware.to_path_buf(),
        built: built.to_string(),
        robot,
        wanted: wanted.to_string(),
        triple: wanted.linux_triple().unwrap_or("<the robot's target triple>").to_string(),
    };
    if let Some(t) = &a.target {
        let want = Arch::of_triple(t).ok_or_else(|| FlashError::UnknownTarget(t.clone()))?;
        if want != built {
            return Err(mismatch(format!("--target {t}"), want).into());
        }
    }
    match &a.ssh {
        None => match arch::of_root(&a.target_root) {
            Some((robot, from)) if robot != built => {
                Err(mismatch(format!("the robot root {} ({})", a.target_root.display(), from.display()), robot).into())
            }
            Some((robot, from)) => {
                println!("architecture: firmware {built}, robot root {robot} ({})", from.display());
                Ok(())
            }
            None => {
                println!(
                    "architecture: firmware {built}; {} has no bin/sh, usr/bin/env or sbin/init to compare with{}",
                    a.target_root.display(),
                    match &a.target {
                        Some(t) => format!(" (matches --target {t})"),
                        None => " (pass --target TRIPLE to state the robot's)".into(),
                    }
                );
                Ok(())
            }
        },
        Some(dest) => {
            let cmd = ["ssh", dest.as_str(), "uname -m"];
            let shown: Vec<String> = cmd.iter().map(|s| shell_quote(s)).collect();
            if a.dry_run {
                println!("{}   # the firmware is {built}: any other answer is refused", shown.join(" "));
                return Ok(());
            }
            let out = std::process::Command::new(cmd[0])
                .args(&cmd[1..])
                .output()
                .context("running ssh for the robot's `uname -m`")?;
            anyhow::ensure!(
                out.status.success(),
                "`{}` failed ({}): {}",
                shown.join(" "),
                out.status,
                String::from_utf8_lossy(&out.stderr).trim()
            );
            let machine = String::from_utf8_lossy(&out.stdout).trim().to_string();
            let robot = Arch::of_machine(&machine)
                .with_context(|| format!("the robot {dest} reports `uname -m` = {machine:?}, a CPU this tool does not know"))?;
            if robot != built {
                return Err(mismatch(format!("the robot {dest} (uname -m: {machine})"), robot).into());
            }
            println!("architecture: firmware {built}, robot {dest} {robot} (uname -m: {machine})");
            Ok(())
        }
    }
}

/// Runs `omnidrive flash`.
pub fn flash(a: &FlashArgs) -> anyhow::Result<()> {
    let firmware = firmware_path(a)?;
    check_arch(a, &firmware)?;
    match &a.ssh {
        None if a.dry_run => {
            let tmp = std::env::temp_dir().join(format!("omnidrive-flash-{}", std::process::id()));
            let r = stage_bundle(&tmp, &firmware, &a.model, &a.config);
            let _ = fs::remove_dir_all(&tmp);
            let (hashes, crc) = r?;
            println!(
                "dry run: bundle verified (model crc32 {crc:08x}); would install into {}",
                a.target_root.join(INSTALL_DIR).join(CURRENT).display()
            );
            for (f, h) in hashes {
                println!("  {h}  {f}");
            }
            Ok(())
        }
        None => {
            let inst = install_local(&a.target_root, &firmware, &a.model, &a.config)?;
            println!(
                "installed {} (model crc32 {:08x}){}",
                inst.current.display(),
                inst.model_crc32,
                if inst.kept_previous {
                    "; previous bundle kept in current.prev"
                } else {
                    ""
                }
            );
            for (f, h) in inst.hashes {
                println!("  {h}  {f}");
            }
            Ok(())
        }
        Some(dest) => {
            let stage =
                std::env::temp_dir().join(format!("omnidrive-flash-{}", std::process::id()));
            let (_, crc) = stage_bundle(&stage, &firmware, &a.model, &a.config)?;
            println!("bundle verified locally (model crc32 {crc:08x})");
            let cmds = ssh_commands(dest, &a.target_root, &stage);
            let mut result = Ok(());
            for c in &cmds {
                let shown: Vec<String> = c.iter().map(|s| shell_quote(s)).collect();
                println!("{}", shown.join(" "));
                if a.dry_run {
                    continue;
                }
                let st = std::process::Command::new(&c[0])
                    .args(&c[1..])
                    .status()
                    .with_context(|| format!("running {}", c[0]));
                match st {
                    Ok(s) if s.success() => {}
                    Ok(s) => {
                        result = Err(anyhow::anyhow!(
                            "{} failed ({s}); the robot's installed bundle is unchanged unless the last step ran",
                            c[0]
                        ));
                        break;
                    }
                    Err(e) => {
                        result = Err(e);
                        break;
                    }
                }
            }
            let _ = fs::remove_dir_all(&stage);
            result
        }
    }
}
