"""Smallest stiffness loss per corner that vibsep_core.diagnosis finds with 95 % reliability.

For beta = 0 and 45 deg, each corner and each loss, the nonlinear twin runs 28 s with that
spring weakened (the last 20 s diagnosed, shaft angle as phase reference) and its sensors are
read with default noise under ``--seeds`` noise seeds (the run is deterministic; the noise
differs). A loss counts as found in one seed when the weakened corner has the lowest estimated
factor and its loss exceeds two of its standard deviations. Prints a table (markdown) and
writes a PNG of the detection rate against loss.

Two more rows tell the causes apart: material on the deck (a fraction of the frame's mass, 0.1 m
above its centre of mass, where the nominal puts it) counts as found when the diagnosis says
"overload" and no exciter; exciter 2's unbalance loss when it names exciter 2 and finds no
material; both with the shaft angle and, in the rows "(no shaft angle)", without it.

    python launch_scripts/bench/identifiability.py [--seeds 20] [--out out/identifiability.png]
"""

import argparse
import math
from pathlib import Path

import numpy as np
from tqdm import tqdm

from vibsep_core import diagnosis, integrate, sensors
from vibsep_core.params import load_params

LOSSES = (0.005, 0.01, 0.02, 0.03, 0.05, 0.08)
BETAS_DEG = (0.0, 45.0)
RELIABILITY = 0.95
MATERIAL_FRACTIONS = (0.01, 0.02, 0.05, 0.1)
UNBALANCE_LOSSES = (0.02, 0.05, 0.1, 0.2)
DECK = (-0.1, 0.0, 0.0)  # 0.1 m above the centre of mass (paper x points down)


def detection_rates(seeds):
    nominal = load_params()
    rates = np.zeros((len(BETAS_DEG), 4, len(LOSSES)))
    with tqdm(total=rates.size * seeds, unit="diagnosis") as bar:
        for b, beta_deg in enumerate(BETAS_DEG):
            params = nominal.replace(beta=math.radians(beta_deg))
            for corner in range(4):
                for k, loss in enumerate(LOSSES):
                    factors = [1.0] * 4
                    factors[corner] = 1.0 - loss
                    run = integrate.simulate(params.replace(spring_stiffness_factors=factors), 28.0)
                    found = 0
                    for seed in range(seeds):
                        samples = sensors.read_trajectory(sensors.SensorSet.corners(params, seed=seed), run)
                        result = diagnosis.diagnose(samples.linear_acceleration, samples.rate, params,
                                                    shaft_angle=np.interp(samples.t, run.t, run.q[:, 6]))
                        estimate, std = result.spring_stiffness_factors, result.spring_stiffness_factors_std
                        found += int(np.argmin(estimate) == corner and 1 - estimate[corner] > 2 * std[corner])
                        bar.update()
                    rates[b, corner, k] = found / seeds
    return rates


def _cause_found(result, cause):
    overload = any(text.startswith("overload") for text in result.findings)
    exciter = any(text.startswith("exciter 2 at") for text in result.findings)
    confused = any(text.startswith("these data cannot tell") for text in result.findings)
    if cause == "material":
        return overload and not exciter and not confused
    return exciter and not overload and not confused


def cause_rates(seeds):
    """Detection rate (beta, cause, phase reference, level) of material and exciter 2's loss."""
    nominal = load_params().replace(material_position=DECK)
    levels = {"material": MATERIAL_FRACTIONS, "exciter": UNBALANCE_LOSSES}
    rates = np.zeros((len(BETAS_DEG), 2, 2, len(MATERIAL_FRACTIONS)))
    with tqdm(total=rates.size * seeds, unit="diagnosis") as bar:
        for b, beta_deg in enumerate(BETAS_DEG):
            params = nominal.replace(beta=math.radians(beta_deg))
            for c, cause in enumerate(levels):
                for k, level in enumerate(levels[cause]):
                    changed = (params.replace(material_mass=level * params.M) if cause == "material"
                               else params.replace(unbalance_factors=[1.0, 1.0 - level]))
                    run = integrate.simulate(changed, 28.0)
                    for seed in range(seeds):
                        samples = sensors.read_trajectory(sensors.SensorSet.corners(params, seed=seed), run)
                        angle = np.interp(samples.t, run.t, run.q[:, 6])
                        for r, reference in enumerate((angle, None)):
                            result = diagnosis.diagnose(samples.linear_acceleration, samples.rate, params,
                                                        shaft_angle=reference)
                            rates[b, c, r, k] += _cause_found(result, cause) / seeds
                            bar.update()
    return levels, rates


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=20)
    parser.add_argument("--out", default="out/identifiability.png")
    args = parser.parse_args()
    rates = detection_rates(args.seeds)
    print(f"\nsmallest loss found in >= {RELIABILITY:.0%} of {args.seeds} seeds (losses tried: "
          f"{', '.join(f'{100 * x:g} %' for x in LOSSES)})\n")
    print("| corner | " + " | ".join(f"beta = {b:g} deg" for b in BETAS_DEG) + " |")
    print("|---|" + "---|" * len(BETAS_DEG))
    for corner in range(4):
        cells = []
        for b in range(len(BETAS_DEG)):
            reliable = [loss for loss, rate in zip(LOSSES, rates[b, corner], strict=True) if rate >= RELIABILITY]
            cells.append(f"{100 * reliable[0]:g} %" if reliable else f"> {100 * LOSSES[-1]:g} %")
        print(f"| {corner + 1} ({diagnosis.CORNER_LABELS[corner]}) | " + " | ".join(cells) + " |")
    levels, causes = cause_rates(args.seeds)
    names = {"material": "material on the deck, % of M", "exciter": "exciter 2's unbalance loss"}
    for c, cause in enumerate(levels):
        for r, reference in enumerate(("", " (no shaft angle)")):
            cells = []
            for b in range(len(BETAS_DEG)):
                reliable = [level for level, rate in zip(levels[cause], causes[b, c, r], strict=True)
                            if rate >= RELIABILITY]
                cells.append(f"{100 * reliable[0]:g} %" if reliable else f"> {100 * levels[cause][-1]:g} %")
            print(f"| {names[cause]}{reference} | " + " | ".join(cells) + " |")
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    figure, axes = plt.subplots(1, len(BETAS_DEG), figsize=(10, 4), sharey=True)
    for b, axis in enumerate(axes):
        for corner in range(4):
            axis.plot(100 * np.array(LOSSES), 100 * rates[b, corner], marker="o", label=f"spring {corner + 1}")
        axis.axhline(100 * RELIABILITY, color="grey", linestyle="--")
        axis.set(xscale="log", xlabel="stiffness loss, %", title=f"beta = {BETAS_DEG[b]:g} deg")
    axes[0].set_ylabel(f"found in % of {args.seeds} noise seeds")
    axes[0].legend()
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    figure.tight_layout()
    figure.savefig(args.out, dpi=120)
    print(f"\nwrote {args.out}")


if __name__ == "__main__":
    main()
