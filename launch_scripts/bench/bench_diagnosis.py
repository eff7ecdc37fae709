"""Time of one diagnosis of 20 s of data (4 sensors x 500 Hz), against simulating those 20 s.

    python launch_scripts/bench/bench_diagnosis.py [--repeats 5]

Prints the median wall time of vibsep_core.diagnosis.diagnose with and without the shaft angle
and its ratio to the peer in the same run: integrate.simulate of the same 28 s (RK4, 1 ms) and
sensors.read_trajectory, i.e. making the data. Figures depend on the machine and its load.
"""

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # launch_scripts/: machine.py
from machine import cpu_model

from vibsep_core import diagnosis, integrate, sensors
from vibsep_core.params import load_params


def median_time(function, repeats):
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        function()
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    params = load_params()
    faulty = params.replace(spring_stiffness_factors=[1, 1, 0.6, 1])
    sensor_set = sensors.SensorSet.corners(params)

    def make_data():
        run = integrate.simulate(faulty, 28.0)
        return run, sensors.read_trajectory(sensor_set, run)

    run, samples = make_data()
    angle = np.interp(samples.t, run.t, run.q[:, 6])
    diagnosis.diagnose(samples.linear_acceleration, samples.rate, params, shaft_angle=angle)  # warm caches
    peer = median_time(make_data, args.repeats)
    with_angle = median_time(lambda: diagnosis.diagnose(samples.linear_acceleration, samples.rate, params,
                                                        shaft_angle=angle), args.repeats)
    without = median_time(lambda: diagnosis.diagnose(samples.linear_acceleration, samples.rate, params),
                          args.repeats)
    print(f"CPU: {cpu_model()}; median of {args.repeats}")
    print(f"  make 28 s of data (simulate + read sensors): {peer:.3f} s (peer)")
    print(f"  diagnose 20 s, shaft angle given:  {with_angle:.3f} s ({with_angle / peer:.2f} x peer)")
    print(f"  diagnose 20 s, phase from signals: {without:.3f} s ({without / peer:.2f} x peer)")


if __name__ == "__main__":
    main()
