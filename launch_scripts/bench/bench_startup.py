"""Start-up cost of the ``vibsep`` command, measured in one run on this machine, as ratios.

Times whole processes with warm caches (each command runs once untimed first): the bare
interpreter (``python -c pass``, the peer of every ratio), ``import numpy`` (the floor of any
command that computes), the numba floor (import numba and call one disk-cached kernel: what a
process that runs numba's kernels pays), ``vibsep --help``, ``vibsep simulate --duration 8`` (on
the ahead-of-time compiled kernels of vibsep_core.native when built) and ``vibsep diagnose`` /
``vibsep monitor`` of a 22 s bag of the twin's topics (made here with the test suite's bag
helpers). The commands run in turns, so that a change in the other load of a shared machine
falls on all of them alike; the shortest wall time and the shortest CPU time (user + system) of
each are reported, with their ratios to ``python -c pass`` and to ``import numpy``. Then the
import breakdown of one ``simulate`` (``python -X importtime``) by top-level package, and one
``vibsep bag import`` of a 10 min CSV recording (CPU and wall, once: it takes seconds).

Usage: ``python launch_scripts/bench/bench_startup.py [--quick] [--no-bags]`` (in the environment
of ``launch_scripts/env.sh``).
"""

from __future__ import annotations

import argparse
import collections
import platform
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # launch_scripts/: machine.py
from machine import cpu_model

REPO = Path(__file__).resolve().parents[2]

#: Targets for the whole process, s (printed next to the figures, not asserted).
TARGETS_S = {"vibsep --help": 0.3, "vibsep simulate --duration 8": 0.6, "vibsep diagnose BAG (22 s)": 2.0,
             "vibsep monitor BAG (22 s)": 2.0}
SIMULATE_ARGS = ["simulate", "--duration", "8"]
BAG_S = 22.0
IMPORT_S = 600.0


def vibsep_command() -> list[str]:
    """The ``vibsep`` console script of this interpreter's environment, else ``python -m``."""
    script = Path(sys.executable).parent / "vibsep"
    return [str(script)] if script.exists() else [sys.executable, "-m", "vibsep_core.cli"]


def commands(bag: Path | None) -> dict[str, list[str]]:
    """Name -> argv of each timed process; the first is the peer of the ratios."""
    vibsep = vibsep_command()
    named = {
        "python -c pass": [sys.executable, "-c", "pass"],
        "import numpy": [sys.executable, "-c", "import numpy"],
        "import numba": [sys.executable, "-c", "import numba"],
        "numba floor (import + 1 cached kernel)": [
            sys.executable, "-c", "from vibsep_core.motor import motor_torque; motor_torque(0.0, 1.0, 1.0, 1.0)"],
        "vibsep --help": [*vibsep, "--help"],
        "vibsep simulate --duration 8": [*vibsep, *SIMULATE_ARGS],
    }
    if bag is not None:
        named["vibsep diagnose BAG (22 s)"] = [*vibsep, "diagnose", str(bag)]
        named["vibsep monitor BAG (22 s)"] = [*vibsep, "monitor", str(bag)]
    return named


def _test_helpers() -> None:
    """Put the test suite's helpers (tests/ros/...) on the path: they make the bags and recordings."""
    for folder in ("tests/ros/cli", "tests/ros", "tests/system"):
        if str(REPO / folder) not in sys.path:
            sys.path.insert(0, str(REPO / folder))


def _signals(duration: float):  # type: ignore[no-untyped-def]  # the tests' Signals
    """The default sensors over ``duration`` s of the paper case from rest (the tests' Signals)."""
    import imu_signals
    import numpy as np

    from vibsep_core import integrate, sensors
    from vibsep_core.params import load_params

    params = load_params()
    run = integrate.simulate(params, duration)
    sensor_set = sensors.SensorSet.corners(params)
    samples = sensors.read_trajectory(sensor_set, run)
    ticks = run.t * sensor_set.rate
    on_sample = np.abs(ticks - np.round(ticks)) < 1e-6
    return imu_signals.Signals(
        names=samples.names, stamps_ns=np.round(samples.index * 1e9 / samples.rate).astype(np.int64),
        linear_acceleration=samples.linear_acceleration, angular_velocity=samples.angular_velocity,
        shaft_angle=run.q[on_sample, 6], shaft_speed=run.qd[on_sample, 6], rate=samples.rate)


def make_bag(directory: Path) -> Path:
    """A :data:`BAG_S` s bag of the twin's IMU and joint-state topics, as its logger writes them."""
    _test_helpers()
    from test_monitor_cli import write_project_bag

    signals = _signals(BAG_S)
    return Path(write_project_bag(directory / "bag", signals, "/vibsep", joints=True))


def time_bag_import(directory: Path) -> tuple[float, float, int]:
    """Wall and CPU time (s) of one ``vibsep bag import`` of an :data:`IMPORT_S` s CSV recording, and its size."""
    _test_helpers()
    from test_recording_cli import write_recording

    recording, channel_map = write_recording(directory, _signals(IMPORT_S), "csv", tach=True)
    wall, cpu = run_once([*vibsep_command(), "bag", "import", str(recording), "--channels", str(channel_map),
                          "--out", str(directory / "imported")])
    return wall, cpu, recording.stat().st_size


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
    parser.add_argument("--no-bags", action="store_true", help="leave out diagnose, monitor and bag import")
    args = parser.parse_args(argv)
    repeats = args.repeats or (3 if args.quick else 9)
    from vibsep_core import native

    compiled = "ahead-of-time kernels (vibsep_core.native)" if native.load() else "numba (no current native build)"
    print(f"CPU: {cpu_model()}; Python {platform.python_version()}; best of {repeats} rounds, warm caches; "
          f"simulate on {compiled}")
    with tempfile.TemporaryDirectory(prefix="bench_startup_") as temporary:
        directory = Path(temporary)
        bag = None if args.no_bags else make_bag(directory)
        timings = time_commands(commands(bag), repeats)
        imported = None if args.no_bags else time_bag_import(directory)
    peer_wall, peer_cpu = timings["python -c pass"]
    numpy_wall, numpy_cpu = timings["import numpy"]
    ratios = f"{'x pass':>7} {'x numpy':>7}"
    print(f"{'process':<40} {'wall/s':>8} {ratios} {'CPU/s':>8} {ratios}  target")
    for name, (wall, cpu) in timings.items():
        target = f"<= {TARGETS_S[name]} s wall" if name in TARGETS_S else ""
        print(f"{name:<40} {wall:8.3f} {wall / peer_wall:7.1f} {wall / numpy_wall:7.2f} {cpu:8.3f} "
              f"{cpu / peer_cpu:7.1f} {cpu / numpy_cpu:7.2f}  {target}")
    floor_wall = timings["numba floor (import + 1 cached kernel)"][0]
    simulate_wall = timings["vibsep simulate --duration 8"][0]
    print(f"simulate: {simulate_wall / floor_wall:.2f} x the numba floor, "
          f"{simulate_wall - numpy_wall:+.3f} s wall above import numpy")
    if imported is not None:
        wall, cpu, size = imported
        print(f"vibsep bag import of a {IMPORT_S / 60:.0f} min CSV recording ({size / 1e6:.0f} MB): "
              f"{wall:.2f} s wall, {cpu:.2f} s CPU (once)")

    per_package, total = import_breakdown(["-m", "vibsep_core.cli", *SIMULATE_ARGS])
    print(f"imports of one 'simulate' (python -X importtime, self times): {total:.3f} s")
    for package, seconds in sorted(per_package.items(), key=lambda item: -item[1])[:10]:
        print(f"  {package:<20} {seconds:7.3f} s  {seconds / peer_wall:6.1f} x pass")
    return 0


if __name__ == "__main__":
    sys.exit(main())
