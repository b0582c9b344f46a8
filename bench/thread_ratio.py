"""Shared by the benchmarks' ``--threads`` option: the core's thread counts
measured back to back, and the figures for bench/RESULTS.md."""

from __future__ import annotations

import os
import resource
import statistics


def add_threads(parser) -> None:
    parser.add_argument("--threads", type=int, nargs="*", default=None, metavar="N",
                        help="thread counts of the core to compare, measured back to back in "
                             "each repetition (e.g. --threads 1 2); default: the current count only")


def load() -> str:
    return "load average " + " / ".join(f"{v:.2f}" for v in os.getloadavg())


def interleaved(counts: list[int] | None, repeat: int, measure) -> dict[int, list[float]]:
    """measure(n) -> seconds, for each repetition and each count in turn
    (1, 2, 1, 2, ...), so a change of the machine's load hits both."""
    from dcdc import threads

    counts = counts or [threads.threads()]
    before = threads.threads()
    times: dict[int, list[float]] = {n: [] for n in counts}
    try:
        for _ in range(repeat):
            for n in counts:
                threads.set_threads(n)
                c0 = _cpu()
                times[n].append(measure(n))
                CPU.setdefault(n, []).append(_cpu() - c0)
    finally:
        threads.set_threads(before)
    return times


CPU: dict[int, list[float]] = {}  # process CPU seconds of each measurement, by count (the last call)


def _cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


def cpu_line() -> str:
    """Median CPU seconds per measurement of the last interleaved() call: on
    a loaded machine the wall-clock speed-up is capped by the CPU share the
    process gets; equal CPU for 1 and 2 threads means the threads add no work."""
    out = "; ".join(f"cpu {n} thr {statistics.median(v):.4g} s" for n, v in CPU.items())
    CPU.clear()
    return out


def speedup(times: dict[int, list[float]]) -> str:
    """The medians, and for each count N beyond the first the speed-up S
    against it and Amdahl's serial fraction f = (N/S - 1) / (N - 1)
    (N = 2: f = 2/S - 1)."""
    counts = list(times)
    medians = {n: statistics.median(times[n]) for n in counts}
    parts = [f"{n} thr {medians[n]:.4g} s" for n in counts]
    base = counts[0]
    for n in counts[1:]:
        s = medians[base] / medians[n]
        ratio = n / base
        f = (ratio / s - 1.0) / (ratio - 1.0) if ratio > 1 else float("nan")
        parts.append(f"S({n}/{base}) = {s:.2f}, f = {f:.2f}")
    return "; ".join(parts)
