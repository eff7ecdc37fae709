"""Speed of the vibsep core, measured in one run on this machine, as ratios between peers.

Prints the real-time factor (simulated s per wall-clock s) of the paper case (10 s; the naive
baseline 1 s) for
- the fixed-step RK4 (numba, default 1 ms step) and the adaptive Dormand-Prince 5(4);
- a naive baseline: the same sympy equations lambdified to numpy, ``scipy.integrate.solve_ivp``;
- the MuJoCo model of the same three bodies (RK4 at 0.5 ms);
the cost of one evaluation of the equations of motion and of one RK4 step, the sweep
throughput in cases (8 s each) per second on one and on all cores, and the ratios.

Usage: ``launch_scripts/bench/bench.sh [--quick]``.
"""

from __future__ import annotations

import argparse
import os
import platform
import resource
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # launch_scripts/: machine.py
from machine import cpu_model

from vibsep_core import analysis, integrate, model, params, sweep

#: The MuJoCo model of the same machine is a test oracle: it lives with the tests, not in the product.
TEST_ORACLES = Path(__file__).resolve().parents[2] / "tests" / "core"
PAPER_SECONDS = 10.0
#: The naive baseline runs at about 0.1x real time: 1 s of the run-up (its step size is set by
#: the same fast frame dynamics throughout) gives its rate without a two-minute wait.
NAIVE_SECONDS = 1.0


def best_of(repeats: int, function) -> tuple[float, float]:
    """Shortest wall time and shortest CPU time (s) of ``repeats`` calls.

    On a shared machine the wall time grows with the others' load; this process's CPU time
    (user + system) much less, so both are reported.
    """
    walls, cpus = [], []
    for _ in range(repeats):
        wall, cpu = time.perf_counter(), time.process_time()
        function()
        walls.append(time.perf_counter() - wall)
        cpus.append(time.process_time() - cpu)
    return min(walls), min(cpus)


def children_cpu_s() -> float:
    """CPU time (s) of the finished child processes (the sweep's pool workers)."""
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def factors(seconds: float, timing: tuple[float, float]) -> tuple[float, float]:
    """Real-time factors (simulated s per wall s, per CPU s)."""
    return seconds / timing[0], seconds / timing[1]


def naive_simulation(p: params.Params, duration: float, start_state: np.ndarray):
    """Lambdified sympy equations with solve_ivp: what one writes first."""
    import sympy as sp
    from scipy.integrate import solve_ivp

    from vibsep_core import derivation

    started = time.perf_counter()
    derived = derivation.derive("exact")
    mass_and_force = sp.lambdify([derived.q, derived.q_dot, derived.params],
                                 [derived.mass, derived.force], modules="numpy")
    preparation = time.perf_counter() - started
    vector = p.as_vector()

    def rhs(_t, state):
        mass, force = mass_and_force(state[:7], state[7:], vector)
        force = np.asarray(force, dtype=float).ravel()
        force[6] += p.T_s / p.omega * (p.omega - state[13])
        return np.concatenate([state[7:], np.linalg.solve(np.asarray(mass, dtype=float), force)])

    evaluations = 2000
    started = time.perf_counter()
    for _ in range(evaluations):
        rhs(0.0, start_state)
    evaluation = (time.perf_counter() - started) / evaluations
    wall, cpu = time.perf_counter(), time.process_time()
    solution = solve_ivp(rhs, (0.0, duration), start_state, method="RK45", rtol=1e-8, atol=1e-10,
                         t_eval=np.arange(0.0, duration + 5e-4, 1e-3))
    timing = (time.perf_counter() - wall, time.process_time() - cpu)
    return timing, evaluation, preparation, solution


def steady_y(t, q) -> float:
    """y amplitude at the shaft frequency over the last 2.5 s (whole revolutions)."""
    window = t >= t[-1] - 2.5
    amplitude, _ = analysis.harmonic_amplitude(q[window, 6], q[window, 1])
    return amplitude


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer repeats and sweep cases")
    args = parser.parse_args()
    repeats = 2 if args.quick else 5
    p = params.load_params()
    start_state = model.static_equilibrium("exact", p)
    cores = sweep.available_cores()
    print(f"machine: {cpu_model()} ({cores} usable), Python {platform.python_version()}, "
          f"numpy {np.__version__}")
    print(f"load average {os.getloadavg()[0]:.1f} (1 min) at the start")
    print(f"paper case, {PAPER_SECONDS:g} s from rest, exact kinematics; best of {repeats}\n")

    integrate.simulate(p, 0.01)  # load the compiled kernels before timing
    integrate.simulate(p, 0.01, method="adaptive")
    fixed = {}
    for variant in ("exact", "paper"):
        fixed[variant] = factors(PAPER_SECONDS, best_of(
            repeats, lambda v=variant: integrate.simulate(p, PAPER_SECONDS, variant=v)))
    adaptive = factors(PAPER_SECONDS, best_of(
        max(1, repeats // 2), lambda: integrate.simulate(p, PAPER_SECONDS, method="adaptive")))
    reference = integrate.simulate(p, PAPER_SECONDS, method="adaptive")
    fixed_run = integrate.simulate(p, PAPER_SECONDS)
    fixed_error = abs(steady_y(fixed_run.t, fixed_run.q) / steady_y(reference.t, reference.q) - 1)

    # One evaluation of the equations of motion and one RK4 step, compiled.
    vector, out, work = model.kernel_parameters(p), np.empty(model.STATE_SIZE), model.new_work()
    variant_code = model.VARIANT_CODE["exact"]
    state = start_state.copy()
    state[13] = 0.5 * p.omega
    model.state_derivative(variant_code, state, vector, p.omega, work, out)
    calls = 200_000
    # Called from Python, so this includes the interpreter's call overhead (an upper bound).
    evaluation = best_of(3, lambda: [model.state_derivative(variant_code, state, vector, p.omega,
                                                            work, out)
                                     for _ in range(calls)])[1] / calls
    simulator = integrate.FixedStepSimulator("exact", p)
    simulator.advance(10, p.omega)
    steps = 100_000
    step = best_of(3, lambda: simulator.advance(steps, p.omega))[1] / steps

    naive_timing, naive_evaluation, naive_preparation, naive_solution = naive_simulation(
        p, NAIVE_SECONDS, start_state)
    naive = factors(NAIVE_SECONDS, naive_timing)
    short = integrate.simulate(p, NAIVE_SECONDS, method="adaptive")
    naive_error = np.max(np.abs(naive_solution.y[1] - short.q[:, 1])) / np.max(np.abs(short.q[:, 1]))

    mujoco_rtf, mujoco_error = (float("nan"), float("nan")), float("nan")
    try:
        sys.path.insert(0, str(TEST_ORACLES))
        import mujoco_reference

        mujoco_rtf = factors(PAPER_SECONDS, best_of(
            max(1, repeats // 2),
            lambda: mujoco_reference.simulate_mujoco(p, PAPER_SECONDS, start_state, timestep=5e-4)))
        t_mj, q_mj = mujoco_reference.simulate_mujoco(p, PAPER_SECONDS, start_state, timestep=5e-4)
        mujoco_error = abs(steady_y(t_mj, q_mj) / steady_y(reference.t, reference.q) - 1)
    except ImportError as error:
        print(f"MuJoCo not available: {error}")

    n_cases = 40 if args.quick else 200
    axes = [sweep.parse_vary(f"y_d=0.002:0.019:{n_cases // 10}"), sweep.parse_vary("beta=0:1.5:10")]
    throughput = {}
    with tempfile.TemporaryDirectory() as folder:
        for jobs in sorted({1, cores}):
            out = Path(folder) / f"sweep_{jobs}.csv"
            wall, cpu = time.perf_counter(), time.process_time() + children_cpu_s()
            sweep.run_sweep(axes, out, duration=8.0, jobs=jobs, progress=False)
            throughput[jobs] = (n_cases / (time.perf_counter() - wall),
                                n_cases / (time.process_time() + children_cpu_s() - cpu))

    def row(label, pair, digits=0, note=""):
        print(f"  {label:<34}{pair[0]:10.{digits}f}x {pair[1]:10.{digits}f}x   {note}")

    print("real-time factor (simulated s per wall s, per CPU s):")
    row("fixed-step RK4, 1 ms, exact", fixed["exact"],
        note=f"(steady y within {fixed_error:.1e} of the adaptive rtol 1e-10 run)")
    row("fixed-step RK4, 1 ms, paper", fixed["paper"])
    row("adaptive Dormand-Prince, 1e-10", adaptive)
    row("naive sympy+solve_ivp RK45 1e-8", naive, 2,
        f"(first {NAIVE_SECONDS:g} s; y within {naive_error:.1e} of its peak; derivation + "
        f"lambdify {naive_preparation:.1f} s not counted)")
    row("MuJoCo RK4, 0.5 ms", mujoco_rtf, 1, f"(steady y within {mujoco_error:.1e})")
    print("cost of one evaluation of the equations of motion (state derivative, CPU time):")
    print(f"  compiled {1e9 * evaluation:8.0f} ns (called from Python)   naive "
          f"{1e6 * naive_evaluation:8.1f} us   ratio {naive_evaluation / evaluation:.0f}")
    print(f"cost of one RK4 step: {1e6 * step:.2f} us CPU (real-time factor {1e-3 / step:.0f}x "
          "at 1 ms without output)")
    print(f"sweep throughput, {n_cases} cases of 8 s each (per wall s, per CPU s of all workers):")
    for jobs, (per_wall, per_cpu) in throughput.items():
        print(f"  {jobs} worker(s)  {per_wall:8.1f} cases/s   {per_cpu:8.1f} cases per CPU s")
    print("ratios (wall, CPU):")
    for label, ours, theirs in (("fixed-step / naive", fixed["exact"], naive),
                                ("fixed-step / MuJoCo", fixed["exact"], mujoco_rtf),
                                ("adaptive / naive", adaptive, naive),
                                ("fixed-step / adaptive", fixed["exact"], adaptive)):
        print(f"  {label:<24}{ours[0] / theirs[0]:10.1f} {ours[1] / theirs[1]:10.1f}")
    if cores > 1:
        print(f"  sweep {cores} workers / 1 worker {throughput[cores][0] / throughput[1][0]:8.2f}"
              " (wall; below the worker count when other jobs hold the cores)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
