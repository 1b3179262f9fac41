"""How far the pipeline is from the floor: ``safedrive.train`` against ``benchmarks/floor.py``, whole processes.

    python benchmarks/floor_ratio.py                    # 35k frames, 3 repeats of each (3 to 6 minutes on 2 cores)
    python benchmarks/floor_ratio.py --frames 200000    # the longer run
    python benchmarks/floor_ratio.py --repeats 1        # a quick check of the harness
    python benchmarks/floor_ratio.py --frames 200000 --also ppo.compile=true   # also with the compiled loss

Runs, interleaved (the order alternates between repeats, so a drift in the machine's load hits both):

- ``python -m safedrive.train progress=false logger=none ppo.total_frames=N hydra.run.dir=<tmp dir>``;
- with ``--also OVERRIDE...``, the same safedrive run with those overrides as well;
- ``python benchmarks/floor.py --frames N``;
- ``python -m safedrive.train variant=sfot`` (the bad-input error, which must stop within the 1.5 s target).

Each process is timed from launch to exit, imports and env creation included: wall time, and CPU time (user +
sys of the process and of everything it waited for, from ``os.wait4``). Prints each run, the medians and the
ratios safedrive / floor.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from functools import partial
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
FLOOR = ROOT / "benchmarks" / "floor.py"
ERROR_TARGET_S = 1.5


@dataclass(frozen=True)
class Timing:
    """One process: what ran, its wall and CPU seconds, and the last line it printed."""

    name: str
    wall: float
    cpu: float
    last_line: str


def timed(name: str, command: list[str], workdir: Path, expect: int = 0) -> Timing:
    """Runs ``command`` from the repository root; its output goes to files in ``workdir``."""
    out_path, err_path = workdir / f"{name}.out", workdir / f"{name}.err"
    with out_path.open("wb") as out, err_path.open("wb") as err:
        start = time.perf_counter()
        process = subprocess.Popen(command, cwd=ROOT, stdout=out, stderr=err)
        _, status, usage = os.wait4(process.pid, 0)
        wall = time.perf_counter() - start
    process.returncode = code = os.waitstatus_to_exitcode(status)
    text = (out_path.read_text(errors="replace") + err_path.read_text(errors="replace")).strip()
    if code != expect:
        tail = "\n".join(text.splitlines()[-15:])
        raise SystemExit(f"error: {' '.join(command)} exited with {code}, expected {expect}:\n{tail}")
    last = text.splitlines()[-1] if text else ""
    return Timing(name, wall, usage.ru_utime + usage.ru_stime, last)


def safedrive_run(frames: int, workdir: Path, repeat: int, overrides: tuple[str, ...] = ()) -> Timing:
    name = " ".join(("safedrive", *overrides))
    run_dir = workdir / f"{name.replace(' ', '_').replace('=', '-')}_{repeat}"
    command = [sys.executable, "-m", "safedrive.train", "progress=false", "logger=none", *overrides]
    command += [f"ppo.total_frames={frames}", f"hydra.run.dir={run_dir}"]
    return timed(name, command, workdir)


def floor_run(frames: int, workdir: Path) -> Timing:
    return timed("floor", [sys.executable, str(FLOOR), "--frames", str(frames)], workdir)


def error_run(workdir: Path) -> Timing:
    return timed("variant=sfot", [sys.executable, "-m", "safedrive.train", "variant=sfot"], workdir, expect=2)


def measure(frames: int, repeats: int, workdir: Path, also: tuple[str, ...] = ()) -> list[Timing]:
    """``repeats`` of each run, interleaved (the order rotates between repeats); prints each as it ends."""
    timings: list[Timing] = []
    for repeat in range(repeats):
        runs = [partial(safedrive_run, frames, workdir, repeat), partial(floor_run, frames, workdir)]
        if also:
            runs.insert(1, partial(safedrive_run, frames, workdir, repeat, also))
        shift = repeat % len(runs)
        for run in [*runs[shift:], *runs[:shift], partial(error_run, workdir)]:
            timings.append(run())
        for timing in timings[-len(runs) - 1 :]:
            print(f"  repeat {repeat + 1}: {timing.name}: {timing.wall:.2f} s wall, {timing.cpu:.2f} s CPU", flush=True)
    return timings


def report(timings: list[Timing], frames: int) -> None:
    """The per-run table, the medians, the ratios and the bad-input error against its target."""
    print(f"\n## safedrive against the floor, {frames} frames (whole processes)\n")
    print("| run | wall (s) | CPU (s) |\n|---|---|---|")
    for timing in timings:
        print(f"| {timing.name} | {timing.wall:.2f} | {timing.cpu:.2f} |")

    def median(name: str, field: str) -> float:
        return statistics.median(getattr(t, field) for t in timings if t.name == name)

    ours = [name for name in dict.fromkeys(t.name for t in timings) if name.startswith("safedrive")]
    print("\n| median | wall (s) | CPU (s) | wall / floor | CPU / floor |\n|---|---|---|---|---|")
    floor_wall, floor_cpu = median("floor", "wall"), median("floor", "cpu")
    for name in [*ours, "floor"]:
        wall, cpu = median(name, "wall"), median(name, "cpu")
        print(f"| {name} | {wall:.2f} | {cpu:.2f} | {wall / floor_wall:.2f}x | {cpu / floor_cpu:.2f}x |")

    error = median("variant=sfot", "wall")
    verdict = "met" if error <= ERROR_TARGET_S else "missed"
    printed = next(t.last_line for t in timings if t.name == "variant=sfot")
    print(f"\nbad input (`python -m safedrive.train variant=sfot`): {error:.2f} s wall (median), target")
    print(f"{ERROR_TARGET_S} s: {verdict}. It printed: {printed}")
    print("\nthe floor's last line in each run:")
    for timing in timings:
        if timing.name == "floor":
            print(f"  {timing.last_line}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--frames", type=int, default=35_000, help="total frames of each training run")
    parser.add_argument("--repeats", type=int, default=3, help="runs of each program")
    parser.add_argument("--also", nargs="+", default=[], metavar="OVERRIDE", help="also time safedrive with these")
    args = parser.parse_args()
    if args.frames < 1 or args.repeats < 1:
        parser.error("--frames and --repeats must be positive")
    with tempfile.TemporaryDirectory(prefix="floor_ratio_") as workdir:
        timings = measure(args.frames, args.repeats, Path(workdir), tuple(args.also))
    report(timings, args.frames)


if __name__ == "__main__":
    main()
