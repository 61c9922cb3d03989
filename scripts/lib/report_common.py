"""What the check scripts' report writers (arm_report.py, mcu_report.py) share: the host CPU's
name for the "generated on" line, and writing the Markdown report with its verdict."""
import platform
from pathlib import Path


def cpu() -> str:
    """The host CPU's model name (/proc/cpuinfo), else what Python knows of it."""
    try:
        for line in open("/proc/cpuinfo"):
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def finish(md_path: Path, md: list[str], failures: list[str], tool: str) -> int:
    """Appends the failures to the report, writes and prints it; the exit status (1 on any failure)."""
    if failures:
        md += ["## Failures", ""] + [f"- {f}" for f in failures] + [""]
    md_path.write_text("\n".join(md))
    print("\n".join(md))
    if failures:
        print(f"{tool}: FAILED:\n  " + "\n  ".join(failures))
        return 1
    return 0
