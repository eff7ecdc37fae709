"""Fill numba's on-disk cache of the compiled kernels, so that no process compiles at start.

``python -m vibsep_core.warmup`` (run by ``launch_scripts/setup_env.sh`` when the core's
sources change) first deletes the package's cache, then calls every disk-cached kernel
through the public entry points of the CLI, the live twin's simulator node and the tests, for
both model variants and with the argument types those callers pass, so that each is compiled
once for the signatures the processes load.

Why delete first: numba checks a cached kernel against its own source file only, so a
kernel that calls code of another module (``integrate.rk4_run`` calls ``model`` and
``_generated``) would keep running the old code after that module changed.

The cache is numba's default: ``__pycache__`` next to each module, i.e. inside the checkout
for the editable install, shared by every process that imports this package from it
(unless ``NUMBA_CACHE_DIR`` points elsewhere).
"""

from __future__ import annotations

import argparse
import sys
import time

#: Simulated s of the warm-up runs: enough for a few steps and samples of each integrator.
WARMUP_SECONDS = 0.01


def warm_kernels() -> int:
    """Call every disk-cached kernel once per variant; return the number of calls made."""
    import numpy as np

    from . import analysis, integrate, model, sensors
    from .params import load_params

    params = load_params()
    calls = 0
    for variant in model.VARIANTS:
        # The CLI and the tests: both integrators, the equilibrium (dynamics), torque of a record.
        fixed = integrate.simulate(params, WARMUP_SECONDS, variant=variant)
        integrate.simulate(params, WARMUP_SECONDS, variant=variant, method="adaptive")
        state = fixed.q[-1], fixed.qd[-1]
        full_state = np.concatenate(state)
        model.accelerations(variant, full_state, params, params.omega)
        model.total_energy(variant, full_state, params)
        analysis.modes(params, variant=variant)
        # The simulator node: stepwise RK4 and the live virtual IMUs.
        simulator = integrate.FixedStepSimulator(variant, params)
        simulator.advance(2, params.omega)
        sensor_set = sensors.SensorSet.corners(params)
        sensors.LiveSensors(sensor_set, variant, params).read(simulator.state, params.omega, 0)
        # Recorded runs: the IMUs along a trajectory.
        sensors.read_trajectory(sensor_set, fixed)
        calls += 9
        # The ungeared machine (a motor per shaft): its integrators, state and stepwise RK4.
        ungeared = params.replace(drive="self_synchronised")
        sync = integrate.simulate(ungeared, WARMUP_SECONDS, variant=variant)
        integrate.simulate(ungeared, WARMUP_SECONDS, variant=variant, method="adaptive")
        sync_state = np.concatenate([sync.q[-1], sync.qd[-1]])
        model.accelerations(variant, sync_state, ungeared, params.omega)
        model.total_energy(variant, sync_state, ungeared)
        sync_simulator = integrate.FixedStepSimulator(variant, ungeared)
        sync_simulator.advance(2, params.omega, params.omega_2)
        sync_sensors = sensors.SensorSet.corners(ungeared)
        sensors.LiveSensors(sync_sensors, variant, ungeared).read(sync_simulator.state, params.omega, 0,
                                                                  params.omega_2)
        sensors.read_trajectory(sync_sensors, sync)
        calls += 7
    return calls


def main(argv: list[str] | None = None) -> int:
    """Clear the package's numba cache and compile every kernel into it."""
    parser = argparse.ArgumentParser(prog="python -m vibsep_core.warmup", description=__doc__.splitlines()[0])
    parser.add_argument("--keep", action="store_true", help="keep the existing cache (only fill what is missing)")
    args = parser.parse_args(argv)
    if not args.keep:
        from .derivation import clear_compiled_cache  # the one place that knows the cache's files

        clear_compiled_cache()
    start = time.perf_counter()
    calls = warm_kernels()
    print(f"vibsep_core.warmup: {calls} kernel entry points compiled or loaded in "
          f"{time.perf_counter() - start:.1f} s", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
