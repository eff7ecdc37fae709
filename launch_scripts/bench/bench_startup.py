"""Start-up cost of the ``vibsep`` command, measured in one run on this machine, as ratios.

Times whole processes with warm caches (each command runs once untimed first): the bare
interpreter (``python -c pass``, the peer of every ratio), the numba floor (import numba and
call one disk-cached kernel: what any process that runs the physics pays), ``vibsep --help``
and ``vibsep simulate --duration 8``. The commands run in turns, so that a change in the other
load of a shared machine falls on all of them alike; the shortest wall time and the shortest
CPU time (user + system) of each are reported. Then the import breakdown of one
``simulate`` (``python -X importtime``) by top-level package.

Usage: ``python launch_scripts/bench/bench_startup.py [--quick]`` (in the environment of
``launch_scripts/env.sh``).
"""

from __future__ import annotations

import argparse
import collections
import platform
import resource
import subprocess
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # launch_scripts/: machine.py
from machine import cpu_model

#: Targets of issue 9 for the whole process, s (printed next to the figures, not asserted).
TARGETS_S = {"vibsep --help": 0.3, "vibsep simulate --duration 8": 0.6}
SIMULATE_ARGS = ["simulate", "--duration", "8"]


def vibsep_command() -> list[str]:
    """The ``vibsep`` console script of this interpreter's environment, else ``python -m``."""
    script = Path(sys.executable).parent / "vibsep"
    return [str(script)] if script.exists() else [sys.executable, "-m", "vibsep_core.cli"]


def commands() -> dict[str, list[str]]:
    """Name -> argv of each timed process; the first is the peer of the ratios."""
    vibsep = vibsep_command()
    return {
        "python -c pass": [sys.executable, "-c", "pass"],
        "import numba": [sys.executable, "-c", "import numba"],
        "numba floor (import + 1 cached kernel)": [
            sys.executable, "-c", "from vibsep_core.motor import motor_torque; motor_torque(0.0, 1.0, 1.0, 1.0)"],
        "vibsep --help": [*vibsep, "--help"],
        "vibsep simulate --duration 8": [*vibsep, *SIMULATE_ARGS],
    }


def run_once(argv: list[str]) -> tuple[float, float]:
    """Wall time and CPU time (s) of one run of ``argv``; raises on a non-zero exit."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    start = time.perf_counter()
    subprocess.run(argv, check=True, stdout=subprocess.DEVNULL)
    wall = time.perf_counter() - start
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return wall, (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


def time_commands(named: dict[str, list[str]], repeats: int) -> dict[str, tuple[float, float]]:
    """Shortest wall and CPU time of each command over ``repeats`` rounds (after one warm-up)."""
    for argv in named.values():
        run_once(argv)  # warm: numba's disk cache compiled, files in the page cache
    walls = collections.defaultdict(list)
    cpus = collections.defaultdict(list)
    for _ in range(repeats):
        for name, argv in named.items():
            wall, cpu = run_once(argv)
            walls[name].append(wall)
            cpus[name].append(cpu)
    return {name: (min(walls[name]), min(cpus[name])) for name in named}


def import_breakdown(argv: list[str]) -> tuple[dict[str, float], float]:
    """Import time (s, self times summed) per top-level package of one run, and the total."""
    result = subprocess.run([sys.executable, "-X", "importtime", *argv], check=True,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    per_package: dict[str, float] = collections.defaultdict(float)
    for line in result.stderr.splitlines():
        if not line.startswith("import time:") or "self [us]" in line:
            continue
        fields = line[len("import time:"):].split("|")
        self_us, name = int(fields[0]), fields[2].strip()
        per_package[name.split(".")[0]] += self_us * 1e-6
    return dict(per_package), sum(per_package.values())


def main(argv: list[str] | None = None) -> int:
    """Print the start-up figures."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="3 rounds instead of 9")
    parser.add_argument("--repeats", type=int, default=None, help="rounds of every command")
    args = parser.parse_args(argv)
    repeats = args.repeats or (3 if args.quick else 9)
    named = commands()
    print(f"CPU: {cpu_model()}; Python {platform.python_version()}; best of {repeats} rounds, warm caches")
    timings = time_commands(named, repeats)
    peer_wall, peer_cpu = timings["python -c pass"]
    print(f"{'process':<40} {'wall/s':>8} {'x pass':>8} {'CPU/s':>8} {'x pass':>8}  target")
    for name, (wall, cpu) in timings.items():
        target = f"<= {TARGETS_S[name]} s wall" if name in TARGETS_S else ""
        print(f"{name:<40} {wall:8.3f} {wall / peer_wall:8.1f} {cpu:8.3f} {cpu / peer_cpu:8.1f}  {target}")
    floor_wall = timings["numba floor (import + 1 cached kernel)"][0]
    simulate_wall = timings["vibsep simulate --duration 8"][0]
    print(f"simulate above the numba floor: {simulate_wall - floor_wall:.3f} s wall "
          f"({simulate_wall / floor_wall:.2f} x the floor)")

    per_package, total = import_breakdown(["-m", "vibsep_core.cli", *SIMULATE_ARGS])
    print(f"imports of one 'simulate' (python -X importtime, self times): {total:.3f} s")
    for package, seconds in sorted(per_package.items(), key=lambda item: -item[1])[:10]:
        print(f"  {package:<20} {seconds:7.3f} s  {seconds / peer_wall:6.1f} x pass")
    return 0


if __name__ == "__main__":
    sys.exit(main())
