"""How many threads the C++ core's parallel loops use (docs/architecture.md,
"Threads").

The core runs independent work (certificate segments and pairs, the
simulator's vehicles, the fit's residual blocks, the prediction's draws) on
one OpenMP pool. Its results do not depend on the count: every reduction is
taken in item order. The default is the machine's cores; ``DCDC_THREADS``
in the environment sets it when ``dcdc`` is imported, ``--threads N`` on any
command, and :func:`set_threads` from Python.
"""

from __future__ import annotations

import os
from concurrent.futures import ThreadPoolExecutor
from typing import Callable, Iterable, TypeVar

from . import _core

T = TypeVar("T")
R = TypeVar("R")

ENV = "DCDC_THREADS"
MAX_THREADS = 1024


def parse(value: object, source: str) -> int:
    """A thread count from a command line or the environment, or ValueError
    naming `source` and the value."""
    try:
        n = int(str(value).strip())
    except ValueError:
        n = 0
    if not 1 <= n <= MAX_THREADS or str(value).strip() != str(n):
        raise ValueError(f"{source}={value!r}: must be a whole number of threads from 1 to {MAX_THREADS}")
    return n


def set_threads(n: int) -> None:
    """Every parallel loop of the core uses `n` threads from now on."""
    _core.set_threads(parse(n, "threads"))


def threads() -> int:
    """The threads the core's loops use now."""
    return _core.threads()


def map_in_order(fn: Callable[[T], R], items: Iterable[T], most: int | None = None) -> list[R]:
    """[fn(x) for x in items] on up to threads() Python threads (and at most
    `most`: each item in flight holds its own arrays), for work that spends
    its time in numpy and the core, which release the GIL: the
    certificates' legs and segments. Each of the k threads limits the core's
    loops it calls to threads() // k (at least 1), so the machine runs
    threads() threads, not k times that. The results come in item order, so
    nothing depends on the count; an exception is the first item's in order
    that raised one, and the items not yet started are then dropped."""
    items = list(items)
    workers = min(threads(), len(items), most or len(items))
    if workers <= 1:
        return [fn(x) for x in items]
    pool = ThreadPoolExecutor(max_workers=workers, thread_name_prefix="dcdc-map",
                              initializer=_core.limit_this_thread,
                              initargs=(max(1, threads() // workers),))
    try:
        return list(pool.map(fn, items))
    finally:
        pool.shutdown(wait=True, cancel_futures=True)


def hardware_threads() -> int:
    """The cores this process may run on."""
    return _core.hardware_threads()


def from_environment() -> None:
    """Checks ``DCDC_THREADS`` if it is set: ValueError naming it if it is
    not a thread count. The core reads a valid one itself (threads.hpp)."""
    value = os.environ.get(ENV)
    if value is not None and value.strip():
        parse(value, ENV)
