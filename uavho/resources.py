"""Memory checks made before large allocations, so that a too-large job is refused with the size it
would need instead of failing half-way (or being killed by the OS)."""

from __future__ import annotations

from .errors import ConfigError


def available_memory_bytes() -> int | None:
    """MemAvailable of /proc/meminfo (None where it cannot be read)."""
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        return None
    return None


def peak_rss_bytes() -> int:
    """This process's peak resident memory (VmHWM). Unlike ``getrusage``'s ru_maxrss it starts
    afresh at exec, so a child of a large process is measured on its own."""
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) * 1024
    raise OSError("VmHWM not found in /proc/self/status")


def check_memory(need_bytes: int, what: str, hint: str, available: int | None = None) -> None:
    """Raise :class:`ConfigError` if ``need_bytes`` exceeds 80 % of the available memory."""
    have = available_memory_bytes() if available is None else available
    if have is not None and need_bytes > 0.8 * have:
        raise ConfigError(f"{what} would need {need_bytes / 2**30:.2f} GiB but only "
                          f"{have / 2**30:.2f} GiB are available; {hint}")
