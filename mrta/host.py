"""How much of the host's CPU this machine got: the ``steal`` time of Linux ``/proc/stat``.

On a virtual machine the hypervisor may run other guests on this machine's cores; the time a
core was ready to run but not given the CPU is counted as steal. A training run's frames per
second or a benchmark's rate measured while steal was high is not the machine's own rate, so
the trainer logs it (``time/cpu_steal``) and the benchmarks print it beside their figures.
"""

from __future__ import annotations

from pathlib import Path

STAT = Path("/proc/stat")

HIGH_STEAL = 0.05
"""Steal above this fraction of the CPU time makes a timing a busy host's, not this machine's."""


def cpu_times(stat: Path = STAT) -> tuple[int, int] | None:
    """``(steal, total)`` CPU ticks since boot over all cores, from the ``cpu`` line of ``stat``
    (user nice system idle iowait irq softirq steal ...; guest time is already in user);
    ``None`` where the file is absent or has no steal column (not Linux, or a kernel before 2.6.11)."""
    try:
        first = stat.read_text().splitlines()[0].split()
    except (OSError, IndexError):
        return None
    if first[:1] != ["cpu"] or len(first) < 9:
        return None
    ticks = [int(x) for x in first[1:9]]
    return ticks[7], sum(ticks)


class StealMeter:
    """The fraction of CPU time stolen between successive ``fraction()`` calls (the first since
    construction)."""

    def __init__(self, stat: Path = STAT) -> None:
        self.stat = stat
        self._last = cpu_times(stat)

    def fraction(self) -> float | None:
        """Steal over total ticks since the last call; ``None`` without ``/proc/stat`` or when no
        tick passed."""
        now = cpu_times(self.stat)
        last, self._last = self._last, now
        if now is None or last is None or now[1] <= last[1]:
            return None
        return (now[0] - last[0]) / (now[1] - last[1])


def describe(steal: float | None) -> str:
    """One line for a benchmark's output: the steal measured over it, and whether it was high."""
    if steal is None:
        return "host CPU steal: not measured (no /proc/stat)"
    verdict = " (high: a busy host's timing, not this machine's)" if steal > HIGH_STEAL else ""
    return f"host CPU steal: {100 * steal:.1f}%{verdict}"
