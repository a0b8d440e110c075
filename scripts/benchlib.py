"""What every benchmark script reports about the machine it ran on (imported by the scripts in
this folder, which run with it on sys.path)."""

from __future__ import annotations

import datetime
import os
import platform


def cpu_model() -> str:
    """The CPU model name from /proc/cpuinfo (or what platform knows)."""
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def loadavg() -> list[float]:
    """1/5/15-minute load averages, rounded; empty where the OS has none."""
    try:
        return [round(v, 2) for v in os.getloadavg()]
    except OSError:
        return []


def machine_info() -> dict:
    """CPU, cores (logical and usable), Python, platform, UTC date, load average now."""
    try:
        usable = len(os.sched_getaffinity(0))
    except AttributeError:
        usable = os.cpu_count() or 0
    return {"cpu_model": cpu_model(), "cores_logical": os.cpu_count() or 0, "cores_usable": usable,
            "python": f"{platform.python_implementation()} {platform.python_version()}",
            "platform": platform.platform(),
            "date_utc": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
            "loadavg_start": loadavg()}
