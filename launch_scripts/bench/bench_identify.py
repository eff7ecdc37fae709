"""Time of ``identify`` and ``calibrate`` on a 60 s braked stop (4 sensors x 500 Hz), against making it.

    python launch_scripts/bench/bench_identify.py [--repeats 1] [--whole-process]

The recording is the identification tests' (tests/core/passage_recordings.py: the nonlinear twin
stepped by FixedStepSimulator and read by LiveSensors with the default noise) of a machine with
its frame 20 % heavier and its springs and damping changed: 5 s of steady running, then the
setpoint braked to 0 over 50 s. Prints the median wall time of vibsep_core.identify.identify and
vibsep_core.calibrate.calibrate (the issue asks each command to take at most 10 s on 60 s), what
they found, and the peer in the same run: making the recording. With ``--whole-process`` also the
commands as a user runs them, each a whole process on the recording written as a plant's CSV:
``vibsep identify``, ``vibsep calibrate``, then ``vibsep diagnose`` of a 60 s steady run of the
machine against the calibrated machine file, with ``python -c pass`` as the floor. Figures depend
on the machine and its load; nothing is asserted.
"""

import argparse
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # launch_scripts/: machine.py
sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "tests" / "core"))  # passage_recordings.py
from bench_startup import vibsep_command
from machine import cpu_model
from passage_recordings import changed_machine, record_passage, write_csv

from vibsep_core import analysis, calibrate, identify
from vibsep_core.params import load_params


def median_time(function, repeats):
    times, result = [], None
    for _ in range(repeats):
        start = time.perf_counter()
        result = function()
        times.append(time.perf_counter() - start)
    return statistics.median(times), result


def process_time(command, repeats):
    """Median wall time of ``command`` run as a whole process (its output discarded), s."""
    return median_time(lambda: subprocess.run(command, check=True, stdout=subprocess.DEVNULL), repeats)[0]


def time_commands(machine, passage_recording, repeats):
    """Print the wall time of identify, calibrate and diagnose as whole processes on 60 s CSVs."""
    steady = record_passage(machine, duration=60.0, steady_s=60.0, rate=500.0, seed=1)
    vibsep = vibsep_command()
    with tempfile.TemporaryDirectory() as folder:
        passage_dir, steady_dir = Path(folder, "passage"), Path(folder, "steady")
        passage_dir.mkdir()
        steady_dir.mkdir()
        passage_csv, passage_map = write_csv(passage_recording, passage_dir)
        steady_csv, steady_map = write_csv(steady, steady_dir)
        machine_file = Path(folder, "machine.yaml")
        floor = process_time([sys.executable, "-c", "pass"], repeats)
        times = {
            "vibsep identify": process_time([*vibsep, "identify", str(passage_csv), "--channels", str(passage_map),
                                             "--json"], repeats),
            "vibsep calibrate": process_time([*vibsep, "calibrate", str(passage_csv), "--channels", str(passage_map),
                                              "--out", str(machine_file), "--json"], repeats),
            "vibsep diagnose --config machine.yaml": process_time(
                [*vibsep, "diagnose", str(steady_csv), "--channels", str(steady_map), "--config", str(machine_file),
                 "--window", "50", "--json"], repeats),
        }
    print(f"  whole processes on 60 s CSV recordings at 500 Hz (python -c pass: {floor:.3f} s; bound 10 s each):")
    for name, seconds in times.items():
        print(f"    {name:<38} {seconds:6.2f} s")


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=1)
    parser.add_argument("--whole-process", action="store_true",
                        help="also time the vibsep commands as whole processes on CSV recordings")
    args = parser.parse_args()
    nominal = load_params()
    machine = changed_machine(nominal, mass=1.2, k_y=0.85, k_z=1.15, damping=0.8)
    peer, recording = median_time(lambda: record_passage(machine, duration=60.0, steady_s=5.0, ramp_s=50.0,
                                                         rate=500.0), args.repeats)
    passage = identify.passage_from_sensors(recording.stamps_ns, recording.acceleration, recording.names,
                                            recording.stamps_ns, recording.shaft_angle)
    identify_s, found = median_time(lambda: identify.identify(passage), args.repeats)
    calibrate_s, fitted = median_time(lambda: calibrate.calibrate([passage], nominal), args.repeats)
    expected = analysis.modes(machine)
    print(f"CPU: {cpu_model()}; median of {args.repeats}")
    print(f"  make the 60 s recording (FixedStepSimulator + LiveSensors): {peer:.2f} s (peer)")
    print(f"  identify:  {identify_s:.2f} s ({identify_s / peer:.2f} x peer)")
    for mode in found.modes:
        nearest = min(range(6), key=lambda i: abs(expected["natural_frequencies_hz"][i] - mode.frequency_hz))
        print(f"    {mode.frequency_hz:.4f} +/- {mode.frequency_hz_std:.4f} Hz (linearisation "
              f"{expected['natural_frequencies_hz'][nearest]:.4f}), zeta {mode.damping_ratio:.4f} +/- "
              f"{mode.damping_ratio_std:.4f} ({expected['damping_ratios'][nearest]:.4f})")
    print(f"  calibrate: {calibrate_s:.2f} s ({calibrate_s / peer:.2f} x peer)")
    for key, value in fitted.parameters.items():
        true = getattr(machine, key)
        state = ("not determined" + (", effective" if key in fitted.effective else "")
                 if key in fitted.not_determined else f"{100 * (value / true - 1):+.2f} %")
        print(f"    {key:>4} {value:.6g} +/- {fitted.std[key]:.3g} (true {true:.6g}: {state})")
    if args.whole_process:
        time_commands(machine, recording, args.repeats)


if __name__ == "__main__":
    main()
