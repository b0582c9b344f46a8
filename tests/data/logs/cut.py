"""Cut a real flight log down to what dcdc.calibrate reads, for the tests.

    python3 tests/data/logs/cut.py IN.ulg OUT.ulg [--until S] [--every TOPIC=K ...]
    python3 tests/data/logs/cut.py IN.BIN OUT.bin [--until S] [--every-sim 8]

ULog: pyulog reads the file with only dcdc.calibrate.ulog.TOPICS and writes
it back (the header, the formats, the parameters and those topics' data,
unchanged), keeping only the first `--until` seconds from the log's start
and one message in K of the topics named with `--every`. DataFlash: the FMT / FMTU / PARM messages and the messages
dcdc.calibrate.dataflash reads are copied byte for byte in their order;
SIM and SIM2 (logged at the main-loop rate, 400 Hz) are kept one in
`--every-sim`. Nothing is resampled or edited.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[3] / "python"))


def cut_ulog(src: Path, dst: Path, until_s: float | None, every: dict[str, int]) -> None:
    import numpy as np
    from pyulog import ULog

    from dcdc.calibrate.ulog import TOPICS
    ulog = ULog(str(src), list(TOPICS))
    for d in ulog.data_list:
        stamp = d.data["timestamp"]
        keep = np.arange(len(stamp)) % every.get(d.name, 1) == 0
        if until_s is not None:
            keep &= stamp <= ulog.start_timestamp + until_s * 1e6
        d.data = {k: v[keep] for k, v in d.data.items()}
    ulog.write_ulog(str(dst))


def cut_dataflash(src: Path, dst: Path, every_sim: int, until_s: float | None = None) -> None:
    from dcdc.calibrate.dataflash import OPTIONAL, REQUIRED

    data = src.read_bytes()
    keep_names = set(REQUIRED + OPTIONAL) | {"FMT", "FMTU", "UNIT", "MULT"}
    lengths, names = {0x80: 89}, {0x80: "FMT"}
    out = bytearray()
    counts: dict[str, int] = {}
    i = 0
    while i + 3 <= len(data):
        if data[i] != 0xA3 or data[i + 1] != 0x95 or data[i + 2] not in lengths:
            i += 1  # not a message start (garbage at the end of a log): skip a byte
            continue
        kind = data[i + 2]
        size = lengths[kind]
        if i + size > len(data):
            break
        if kind == 0x80:
            t, length = data[i + 3], data[i + 4]
            lengths[t] = length
            names[t] = data[i + 5:i + 9].rstrip(b"\0").decode("ascii", "replace")
        name = names[kind]
        if until_s is not None and name not in ("FMT", "FMTU", "UNIT", "MULT", "PARM"):
            stamp = int.from_bytes(data[i + 3:i + 11], "little")  # TimeUS, every message's first field
            first = stamp if "first" not in counts else counts["first"]
            counts.setdefault("first", first)
            if stamp > first + until_s * 1e6:
                i += size
                continue
        if name in keep_names:
            n = counts.get(name, 0)
            counts[name] = n + 1
            if name not in ("SIM", "SIM2") or n % every_sim == 0:
                out += data[i:i + size]
        i += size
    dst.write_bytes(bytes(out))


def main() -> int:
    p = argparse.ArgumentParser()
    p.add_argument("src", type=Path)
    p.add_argument("dst", type=Path)
    p.add_argument("--every-sim", type=int, default=8)
    p.add_argument("--until", type=float, default=None, metavar="S")
    p.add_argument("--every", nargs="*", default=[], metavar="TOPIC=K")
    a = p.parse_args()
    if a.src.read_bytes()[:4] == b"ULog":
        every = {k: int(v) for k, v in (item.split("=") for item in a.every)}
        cut_ulog(a.src, a.dst, a.until, every)
    else:
        cut_dataflash(a.src, a.dst, a.every_sim, a.until)
    print(f"{a.src} ({a.src.stat().st_size} bytes) -> {a.dst} ({a.dst.stat().st_size} bytes)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
