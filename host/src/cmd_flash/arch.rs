//! Which CPU a binary is built for, and which CPU the robot has, so that `omnidrive flash`
//! never installs an x86 firmware on an ARM robot (or the reverse): the binary's ELF
//! header against the robot's `uname -m` (over ssh) or the ELF of the target root's own
//! programs (a mounted SD card), and against `--target TRIPLE` when given.
use std::fmt;
use std::path::{Path, PathBuf};

use object::{Architecture, Object};

/// A CPU family as the kernel names it (`uname -m`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Arch(Architecture);

impl Arch {
    /// The architecture of an ELF executable, or `None` if `bytes` is not an ELF.
    pub fn of_elf(bytes: &[u8]) -> Option<Arch> {
        if !bytes.starts_with(b"\x7fELF") {
            return None;
        }
        object::File::parse(bytes).ok().map(|f| Arch(f.architecture()))
    }

    /// The architecture of a Rust target triple (`aarch64-unknown-linux-gnu`, …).
    pub fn of_triple(triple: &str) -> Option<Arch> {
        let cpu = triple.split('-').next()?;
        Self::of_machine(cpu)
    }

    /// The architecture `uname -m` reports.
    pub fn of_machine(machine: &str) -> Option<Arch> {
        let a = match machine.trim() {
            "x86_64" | "amd64" => Architecture::X86_64,
            "aarch64" | "arm64" => Architecture::Aarch64,
            m if m.starts_with("arm") || m.starts_with("thumbv7") => Architecture::Arm,
            "i386" | "i486" | "i586" | "i686" | "x86" => Architecture::I386,
            "riscv64" | "riscv64gc" => Architecture::Riscv64,
            _ => return None,
        };
        Some(Arch(a))
    }

    /// The Rust target triple to build a Linux binary for this CPU with (what the
    /// refusal message tells the user to pass to `scripts/cross-build`), or `None` for a
    /// CPU omnidrive has no Linux target for.
    pub fn linux_triple(self) -> Option<&'static str> {
        match self.0 {
            Architecture::X86_64 => Some("x86_64-unknown-linux-gnu"),
            Architecture::Aarch64 => Some("aarch64-unknown-linux-gnu"),
            Architecture::Arm => Some("armv7-unknown-linux-gnueabihf"),
            Architecture::I386 => Some("i686-unknown-linux-gnu"),
            Architecture::Riscv64 => Some("riscv64gc-unknown-linux-gnu"),
            _ => None,
        }
    }
}

impl fmt::Display for Arch {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.0 {
            Architecture::X86_64 => f.write_str("x86_64"),
            Architecture::Aarch64 => f.write_str("aarch64"),
            Architecture::Arm => f.write_str("arm (32-bit)"),
            Architecture::I386 => f.write_str("i686"),
            Architecture::Riscv64 => f.write_str("riscv64"),
            other => write!(f, "{other:?}"),
        }
    }
}

/// Programs every Linux root file system has, in the order they are tried.
const ROOT_PROGRAMS: [&str; 5] = ["bin/sh", "usr/bin/sh", "bin/busybox", "usr/bin/env", "sbin/init"];

/// The architecture of the root file system at `root`: the ELF of its first program of
/// [`ROOT_PROGRAMS`], symbolic links followed *inside* `root` (an absolute link target is
/// the robot's path, not this machine's). `None` when `root` has none of them (an empty
/// folder, a root that is not a Linux system).
pub fn of_root(root: &Path) -> Option<(Arch, PathBuf)> {
    ROOT_PROGRAMS.iter().find_map(|p| {
        let path = resolve_inside(root, Path::new(p))?;
        let bytes = std::fs::read(&path).ok()?;
        Arch::of_elf(&bytes).map(|a| (a, path))
    })
}

/// `rel` under `root`, with symbolic links resolved as the robot would (at most 16 hops).
fn resolve_inside(root: &Path, rel: &Path) -> Option<PathBuf> {
    let mut rel = rel.to_path_buf();
    for _ in 0..16 {
        let path = root.join(&rel);
        let meta = std::fs::symlink_metadata(&path).ok()?;
        if !meta.file_type().is_symlink() {
            return meta.is_file().then_some(path);
        }
        let target = std::fs::read_link(&path).ok()?;
        rel = if target.is_absolute() {
            target.strip_prefix("/").ok()?.to_path_buf()
        } else {
            rel.parent().unwrap_or(Path::new("")).join(target)
        };
    }
    None
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// A 64-byte ELF64 little-endian executable header for `machine` (EM_X86_64 62,
    /// EM_AARCH64 183), no sections: what the check reads.
    pub fn elf_header(machine: u16) -> Vec<u8> {
        let mut h = vec![0u8; 64];
        h[..4].copy_from_slice(b"\x7fELF");
        h[4] = 2; // ELFCLASS64
        h[5] = 1; // little-endian
        h[6] = 1; // EV_CURRENT
        h[16..18].copy_from_slice(&2u16.to_le_bytes()); // ET_EXEC
        h[18..20].copy_from_slice(&machine.to_le_bytes());
        h[20..24].copy_from_slice(&1u32.to_le_bytes());
        h[52..54].copy_from_slice(&64u16.to_le_bytes()); // e_ehsize
        h
    }

    #[test]
    fn elf_triple_and_uname_agree() {
        let aarch64 = Arch::of_elf(&elf_header(183)).unwrap();
        let x86 = Arch::of_elf(&elf_header(62)).unwrap();
        assert_eq!(Some(aarch64), Arch::of_triple("aarch64-unknown-linux-gnu"));
        assert_eq!(Some(aarch64), Arch::of_machine("aarch64\n"));
        assert_eq!(Some(aarch64), Arch::of_machine("arm64"));
        assert_eq!(Some(x86), Arch::of_triple("x86_64-unknown-linux-gnu"));
        assert_eq!(Arch::of_machine("armv7l"), Arch::of_triple("armv7-unknown-linux-gnueabihf"));
        assert_ne!(aarch64, x86);
        assert_eq!(aarch64.to_string(), "aarch64");
        assert_eq!(Arch::of_elf(b"#!/bin/sh\n"), None);
        assert_eq!(Arch::of_machine("sparc64"), None);
        // The triple a refusal suggests maps back to the same CPU.
        for a in [aarch64, x86, Arch::of_machine("armv7l").unwrap(), Arch::of_machine("i686").unwrap()] {
            assert_eq!(Arch::of_triple(a.linux_triple().unwrap()), Some(a), "{a}");
        }
    }

    #[test]
    fn a_root_is_read_through_its_own_symlinks() {
        let d = std::env::temp_dir().join(format!("omnidrive-arch-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(d.join("usr/bin")).unwrap();
        std::fs::create_dir_all(d.join("bin")).unwrap();
        assert_eq!(of_root(&d), None, "an empty root tells nothing");
        std::fs::write(d.join("usr/bin/dash"), elf_header(183)).unwrap();
        // an absolute link, as on a real root: must resolve under d, not on this machine
        std::os::unix::fs::symlink("/usr/bin/dash", d.join("bin/sh")).unwrap();
        let (a, path) = of_root(&d).unwrap();
        assert_eq!(a, Arch::of_machine("aarch64").unwrap());
        assert_eq!(path, d.join("usr/bin/dash"));
        let _ = std::fs::remove_dir_all(&d);
    }
}
