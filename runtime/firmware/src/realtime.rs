//! Opt-in real-time settings (`[realtime]`): lock the process's memory (`mlockall`), run
//! the control thread under `SCHED_FIFO`, pin it to chosen CPUs, and pre-fault its stack
//! so the first deep call after start-up does not take page faults in the control loop.
//!
//! Each setting needs a permission a stock user lacks (`CAP_IPC_LOCK` or a large enough
//! `RLIMIT_MEMLOCK`; `CAP_SYS_NICE` or `RLIMIT_RTPRIO`). A refused one is reported once,
//! with what to grant, and the firmware runs normally: a robot that could not get real-time
//! priority still drives, only with the latency of an ordinary process.

use serde::Deserialize;

/// `[realtime]` (all off by default).
#[derive(Debug, Clone, PartialEq, Eq, Deserialize, Default)]
#[serde(deny_unknown_fields)]
pub struct RealtimeConfig {
    /// `mlockall(MCL_CURRENT | MCL_FUTURE)` at start: no page of the process is paged out
    /// or faulted in later (the arena, the camera buffer and the stack are touched first).
    #[serde(default)]
    pub lock_memory: bool,
    /// `SCHED_FIFO` priority of the control thread, 1..=99 (0 = normal scheduling).
    /// Keep it below the kernel's IRQ threads on PREEMPT_RT (50) unless you know better.
    #[serde(default)]
    pub fifo_priority: u8,
    /// CPUs the control thread may run on (empty = any). Pinning it away from CPU 0
    /// keeps it off the CPU most interrupts land on.
    #[serde(default)]
    pub cpus: Vec<usize>,
    /// Stack pre-faulted at start, KiB (0 = none).
    #[serde(default = "default_prefault_kib")]
    pub prefault_stack_kib: u32,
}

fn default_prefault_kib() -> u32 {
    256
}

impl RealtimeConfig {
    /// Whether any setting is on.
    pub fn any(&self) -> bool {
        self.lock_memory || self.fifo_priority > 0 || !self.cpus.is_empty()
    }

    /// Field errors (checked with the rest of the config at start-up).
    pub fn check(&self) -> Result<(), (&'static str, String)> {
        if self.fifo_priority > 99 {
            return Err((
                "realtime.fifo_priority",
                format!("{} is out of range: SCHED_FIFO priorities are 1..=99 (0 = off)", self.fifo_priority),
            ));
        }
        if let Some(c) = self.cpus.iter().find(|c| **c >= libc::CPU_SETSIZE as usize) {
            return Err(("realtime.cpus", format!("CPU {c} is beyond the {} a CPU set can name", libc::CPU_SETSIZE)));
        }
        if self.prefault_stack_kib > 8 * 1024 {
            return Err((
                "realtime.prefault_stack_kib",
                format!("{} KiB is more than the 8 MiB default stack of a Linux thread", self.prefault_stack_kib),
            ));
        }
        Ok(())
    }
}

/// What happened to one setting.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Outcome {
    /// Not asked for.
    Off,
    /// In effect.
    Applied,
    /// Refused by the kernel: the reason says what permission is missing.
    Refused(String),
}

/// What [`apply`] achieved.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RealtimeReport {
    /// `mlockall`.
    pub lock_memory: Outcome,
    /// `SCHED_FIFO`.
    pub fifo: Outcome,
    /// CPU affinity.
    pub affinity: Outcome,
    /// Stack bytes pre-faulted.
    pub prefaulted_stack_bytes: usize,
}

impl RealtimeReport {
    /// Whether everything asked for is in effect.
    pub fn all_applied(&self) -> bool {
        [&self.lock_memory, &self.fifo, &self.affinity].iter().all(|o| !matches!(o, Outcome::Refused(_)))
    }
}

/// Why a setting failed, in words a robot owner can act on.
pub fn explain(setting: &'static str, err: &std::io::Error) -> String {
    let fix = match (setting, err.raw_os_error()) {
        ("mlockall", Some(libc::EPERM | libc::ENOMEM | libc::EAGAIN)) => {
            "grant CAP_IPC_LOCK (setcap cap_ipc_lock+ep on the binary, or AmbientCapabilities= in the \
             systemd unit) or raise RLIMIT_MEMLOCK (LimitMEMLOCK=infinity)"
        }
        ("SCHED_FIFO", Some(libc::EPERM)) => {
            "grant CAP_SYS_NICE or raise RLIMIT_RTPRIO to the priority (LimitRTPRIO= in the systemd \
             unit, or an rtprio line in /etc/security/limits.conf); in a container, also its RT budget"
        }
        ("CPU affinity", Some(libc::EINVAL)) => "none of the listed CPUs is online (see `nproc`, /sys/devices/system/cpu/online)",
        ("CPU affinity", Some(libc::EPERM)) => "this process may not move itself (a cgroup cpuset forbids these CPUs)",
        _ => "see the error",
    };
    format!("{setting}: {err}: {fix}")
}

/// Applies `cfg` to the calling thread (and, for `mlockall`, the process) after touching
/// `prefault_stack_kib` of stack. Refusals are logged once each as warnings and returned;
/// nothing here fails the start-up.
pub fn apply(cfg: &RealtimeConfig) -> RealtimeReport {
    let prefaulted = prefault_stack(cfg.prefault_stack_kib as usize * 1024);
    let mut report = RealtimeReport {
        lock_memory: Outcome::Off,
        fifo: Outcome::Off,
        affinity: Outcome::Off,
        prefaulted_stack_bytes: prefaulted,
    };
    if !cfg.cpus.is_empty() {
        report.affinity = outcome("CPU affinity", set_affinity(&cfg.cpus));
    }
    if cfg.fifo_priority > 0 {
        report.fifo = outcome("SCHED_FIFO", set_fifo(cfg.fifo_priority));
    }
    if cfg.lock_memory {
        // SAFETY: mlockall takes flags only.
        let rc = unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) };
        let r = if rc == 0 { Ok(()) } else { Err(std::io::Error::last_os_error()) };
        report.lock_memory = outcome("mlockall", r);
    }
    if cfg.any() {
        if report.all_applied() {
            tracing::info!(?cfg, "real-time settings applied");
        } else {
            tracing::warn!("running without some real-time settings (see the warnings above): the loop works, with ordinary-process latency");
        }
    }
    report
}

fn outcome(setting: &'static str, r: std::io::Result<()>) -> Outcome {
    match r {
        Ok(()) => Outcome::Applied,
        Err(e) => {
            let why = explain(setting, &e);
            tracing::warn!("{why}");
            Outcome::Refused(why)
        }
    }
}

fn set_fifo(priority: u8) -> std::io::Result<()> {
    let param = libc::sched_param { sched_priority: priority as libc::c_int };
    // SAFETY: `param` is a live sched_param; 0 = the calling thread.
    let rc = unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) };
    if rc == 0 { Ok(()) } else { Err(std::io::Error::last_os_error()) }
}

fn set_affinity(cpus: &[usize]) -> std::io::Result<()> {
    // SAFETY: an all-zero cpu_set_t is the empty set.
    let mut set: libc::cpu_set_t = unsafe { std::mem::zeroed() };
    for &c in cpus {
        // SAFETY: `c` < CPU_SETSIZE (checked by RealtimeConfig::check; re-checked here).
        if c < libc::CPU_SETSIZE as usize {
            unsafe { libc::CPU_SET(c, &mut set) };
        }
    }
    // SAFETY: `set` is a live cpu_set_t of the size passed; 0 = the calling thread.
    let rc = unsafe { libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set) };
    if rc == 0 { Ok(()) } else { Err(std::io::Error::last_os_error()) }
}

/// Touches `bytes` of stack below the caller so those pages are resident (and, after
/// `mlockall(MCL_CURRENT)`, locked). Returns the bytes touched.
#[inline(never)]
fn prefault_stack(bytes: usize) -> usize {
    const CHUNK: usize = 16 * 1024;
    #[inline(never)]
    fn touch(left: usize) -> usize {
        let mut buf = [0u8; CHUNK];
        // One write per page, kept by black_box so the array is not optimised away.
        for i in (0..CHUNK).step_by(4096) {
            buf[i] = 1;
        }
        std::hint::black_box(&mut buf);
        if left > CHUNK { CHUNK + touch(left - CHUNK) } else { CHUNK }
    }
    if bytes == 0 { 0 } else { touch(bytes) }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn off_by_default_and_nothing_is_touched_but_the_stack() {
        let cfg = RealtimeConfig { prefault_stack_kib: 64, ..Default::default() };
        assert!(!cfg.any());
        let r = apply(&cfg);
        assert_eq!((&r.lock_memory, &r.fifo, &r.affinity), (&Outcome::Off, &Outcome::Off, &Outcome::Off));
        assert_eq!(r.prefaulted_stack_bytes, 64 * 1024);
        assert!(r.all_applied());
    }

    #[test]
    fn out_of_range_settings_are_refused_at_start_up() {
        let bad = RealtimeConfig { fifo_priority: 120, ..Default::default() };
        assert_eq!(bad.check().unwrap_err().0, "realtime.fifo_priority");
        let bad = RealtimeConfig { cpus: vec![5000], ..Default::default() };
        assert_eq!(bad.check().unwrap_err().0, "realtime.cpus");
        assert!(RealtimeConfig { fifo_priority: 80, cpus: vec![1], ..Default::default() }.check().is_ok());
    }

    #[test]
    fn a_refusal_says_which_permission_to_grant() {
        let e = std::io::Error::from_raw_os_error(libc::EPERM);
        assert!(explain("SCHED_FIFO", &e).contains("CAP_SYS_NICE"));
        assert!(explain("mlockall", &std::io::Error::from_raw_os_error(libc::ENOMEM)).contains("RLIMIT_MEMLOCK"));
        assert!(explain("CPU affinity", &std::io::Error::from_raw_os_error(libc::EINVAL)).contains("online"));
    }

    /// Pinning to a CPU this process already may use works for any user; in a thread of
    /// its own so the test runner's other threads keep their affinity.
    #[test]
    fn pinning_to_an_allowed_cpu_is_applied() {
        std::thread::spawn(|| {
            // SAFETY: sched_getcpu takes no arguments.
            let cpu = unsafe { libc::sched_getcpu() };
            assert!(cpu >= 0);
            let r = apply(&RealtimeConfig { cpus: vec![cpu as usize], prefault_stack_kib: 0, ..Default::default() });
            assert_eq!(r.affinity, Outcome::Applied);
            // SAFETY: as above.
            assert_eq!(unsafe { libc::sched_getcpu() }, cpu);
        })
        .join()
        .unwrap();
    }
}
