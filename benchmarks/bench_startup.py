"""Benchmark: how long the command line takes to start, against bare Python on this machine.

Prints medians of whole processes (``--repeats``, default 15), each as the time over a bare
``python -c pass`` measured in the same loop, so a slow or busy machine reads as such:

- ``python -c "import minisim"``;
- ``minisim --help`` and ``minisim run --help`` (``python -m minisim``);
- ``minisim run`` of a missing file (the error path: nothing of the simulator is needed).

    python benchmarks/bench_startup.py [--repeats 15]
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import time

CASES = {
    "import minisim": [sys.executable, "-c", "import minisim"],
    "minisim --help": [sys.executable, "-m", "minisim", "--help"],
    "minisim run --help": [sys.executable, "-m", "minisim", "run", "--help"],
    "minisim run missing.toml": [sys.executable, "-m", "minisim", "run", "missing.toml"],
}


def wall(cmd: list[str]) -> float:
    t0 = time.perf_counter()
    subprocess.run(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, check=False)
    return time.perf_counter() - t0


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=15)
    args = parser.parse_args()
    bare_cmd = [sys.executable, "-c", "pass"]
    times: dict[str, list[float]] = {name: [] for name in ["bare", *CASES]}
    for _ in range(args.repeats):  # interleaved: a load spike hits every case alike
        times["bare"].append(wall(bare_cmd))
        for name, cmd in CASES.items():
            times[name].append(wall(cmd))
    bare = statistics.median(times["bare"])
    print(f"medians of {args.repeats} processes; bare python -c pass: {bare * 1000:.0f} ms")
    for name in CASES:
        t = statistics.median(times[name])
        print(f"  {name:28s} {t * 1000:6.0f} ms  ({(t - bare) * 1000:+5.0f} ms over bare)")


if __name__ == "__main__":
    main()
