"""Time of ``identify`` and ``calibrate`` on a 60 s braked stop (4 sensors x 500 Hz), against making it.

    python launch_scripts/bench/bench_identify.py [--repeats 1]

The recording is the identification tests' (tests/core/passage_recordings.py: the nonlinear twin
stepped by FixedStepSimulator and read by LiveSensors with the default noise) of a machine with
its frame 20 % heavier and its springs and damping changed: 5 s of steady running, then the
setpoint braked to 0 over 50 s. Prints the median wall time of vibsep_core.identify.identify and
vibsep_core.calibrate.calibrate (the issue asks each command to take at most 10 s on 60 s), what
they found, and the peer in the same run: making the recording. Figures depend on the machine
and its load; nothing is asserted.
"""

import argparse
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # launch_scripts/: machine.py
sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "tests" / "core"))  # passage_recordings.py
from machine import cpu_model
from passage_recordings import changed_machine, record_passage

from vibsep_core import analysis, calibrate, identify
from vibsep_core.params import load_params


def median_time(function, repeats):
    times, result = [], None
    for _ in range(repeats):
        start = time.perf_counter()
        result = function()
        times.append(time.perf_counter() - start)
    return statistics.median(times), result


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=1)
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


if __name__ == "__main__":
    main()
