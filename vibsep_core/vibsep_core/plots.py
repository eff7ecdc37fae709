"""PNG pictures of runs, spectra, sifting-surface trajectories, frequency responses and sweeps.

Everything renders with matplotlib's Agg backend (no display needed). Translations are drawn
in mm and rotations in mrad, shaft speed in rad/s, frequencies in Hz.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from pathlib import Path
from typing import TYPE_CHECKING, Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from . import frf, model, sifting, spectrum, steady
from .arrays import FloatArray
from .params import unit

if TYPE_CHECKING:
    from matplotlib.figure import Figure

    from .integrate import Trajectory

DPI = 110
#: (scale, unit) that makes each frame coordinate readable: translations in mm, angles in mrad.
DISPLAY_UNITS = {"x": (1e3, "mm"), "y": (1e3, "mm"), "z": (1e3, "mm"),
                 "psi": (1e3, "mrad"), "theta": (1e3, "mrad"), "phi": (1e3, "mrad")}
SYMBOLS = {"x": "x", "y": "y", "z": "z", "psi": r"$\psi$", "theta": r"$\theta$",
           "phi": r"$\varphi$"}


def _save(figure: Figure, path: str | Path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(path, dpi=DPI)
    plt.close(figure)
    return path


def plot_time_history(trajectory: Trajectory, path: str | Path) -> Path:
    """Six frame coordinates and the shaft speed against time (the paper's Fig. 4).

    Parameters
    ----------
    trajectory : vibsep_core.integrate.Trajectory
    path : str or Path
        PNG to write.
    """
    figure, axes = plt.subplots(7, 1, figsize=(10, 12), sharex=True)
    for axis, (index, name) in zip(axes, enumerate(model.FRAME_COORDINATES), strict=False):
        scale, unit = DISPLAY_UNITS[name]
        axis.plot(trajectory.t, scale * trajectory.q[:, index], lw=0.6)
        axis.set_ylabel(f"{SYMBOLS[name]} ({unit})")
        axis.grid(alpha=0.3)
    axes[-1].plot(trajectory.t, trajectory.qd[:, 6], lw=1.0, label="shaft speed")
    axes[-1].plot(trajectory.t, trajectory.setpoint, lw=0.8, ls="--", label="motor setpoint")
    axes[-1].set_ylabel(r"$\dot\varphi_d$ (rad/s)")
    axes[-1].legend(loc="lower right", fontsize=8)
    axes[-1].grid(alpha=0.3)
    axes[-1].set_xlabel("time (s)")
    figure.suptitle(f"Frame motion from rest ({trajectory.variant} model)")
    figure.tight_layout()
    return _save(figure, path)


def plot_spectra(trajectory: Trajectory, path: str | Path,
                 natural_frequencies_hz: Iterable[float] | None = None) -> Path:
    """Single-sided amplitude spectra of the six frame coordinates (the paper's Fig. 5).

    Over the whole shaft revolutions of the steady window
    (:func:`vibsep_core.spectrum.frame_spectrum`, rectangular window); log amplitude
    axis so that the harmonics show next to the shaft frequency.

    Parameters
    ----------
    trajectory : vibsep_core.integrate.Trajectory
    path : str or Path
        PNG to write.
    natural_frequencies_hz : array_like, optional
        Drawn as dotted vertical lines, Hz.
    """
    shaft_hz = steady.mean_speed(trajectory) / (2 * math.pi)
    result = spectrum.frame_spectrum(trajectory)
    samples = round(1.0 / (result.resolution_hz * (trajectory.t[1] - trajectory.t[0])))
    upper = min(result.frequency_hz[-1], 6.5 * shaft_hz)
    shown = (result.frequency_hz > 0) & (result.frequency_hz <= upper)
    figure, axes = plt.subplots(3, 2, figsize=(11, 9), sharex=True)
    for axis, (index, name) in zip(axes.T.ravel(), enumerate(model.FRAME_COORDINATES), strict=True):
        scale, unit = DISPLAY_UNITS[name]
        amplitude = scale * result.amplitude[shown, index]
        axis.semilogy(result.frequency_hz[shown], np.maximum(amplitude, 1e-12), lw=0.8)
        peak = scale * result.amplitude[result.bin_of(shaft_hz), index]
        axis.plot([shaft_hz], [max(peak, 1e-12)], "o", ms=4, color="C3")
        axis.annotate(f"{peak:.3g} {unit}", (shaft_hz, max(peak, 1e-12)), xytext=(6, 0),
                      textcoords="offset points", fontsize=8, color="C3")
        for frequency in natural_frequencies_hz if natural_frequencies_hz is not None else ():
            if frequency <= upper:
                axis.axvline(frequency, ls=":", lw=0.8, color="0.5")
        axis.set_ylabel(f"{SYMBOLS[name]} amplitude ({unit})")
        axis.grid(alpha=0.3, which="both")
    for axis in axes[-1]:
        axis.set_xlabel("frequency (Hz)")
    figure.suptitle(f"Single-sided amplitude spectra, {samples} samples "
                    f"over whole revolutions (shaft {shaft_hz:.2f} Hz, dotted: natural "
                    "frequencies)", fontsize=10)
    figure.tight_layout()
    return _save(figure, path)


def plot_sifting(result: sifting.SiftingAnalysis, path: str | Path) -> Path:
    """Sifting-point trajectories in their plane of motion, true shape and scale.

    One panel per point, laid out as the points lie on the surface (rows: local ``y``,
    columns: local ``z``). Each trajectory is drawn in its principal plane (major and minor
    axes of its ellipse), turned so that the major axis makes the point's direction angle with
    a horizontal line that stands for the sifting surface; both axes in mm at equal scale. The
    drawing shows shape, size and inclination; the minor axis lies in the trajectory's plane,
    which need not be vertical.

    Parameters
    ----------
    result : vibsep_core.sifting.SiftingAnalysis
    path : str or Path
        PNG to write.
    """
    ys = np.unique(np.round(result.local_points[:, 1], 9))
    zs = np.unique(np.round(result.local_points[:, 2], 9))
    grid = len(ys) * len(zs) == len(result.local_points)
    rows, columns = (len(ys), len(zs)) if grid else (1, len(result.local_points))
    figure, axes = plt.subplots(rows, columns, figsize=(3.3 * columns, 3.1 * rows + 0.8),
                                squeeze=False)
    limit = 1e3 * max(max(m.peak_to_peak_m for m in result.points) * 0.6, 1e-9)
    for index, (position, metrics) in enumerate(zip(result.local_points, result.points, strict=True)):
        if grid:
            row = len(ys) - 1 - int(np.argmin(np.abs(ys - position[1])))
            axis = axes[row, int(np.argmin(np.abs(zs - position[2])))]
        else:
            axis = axes[0, index]
        displacement = result.positions[:, index] - result.positions[:, index].mean(axis=0)
        _, _, principal = np.linalg.svd(displacement, full_matrices=False)
        along, across = 1e3 * displacement @ principal[0], 1e3 * displacement @ principal[1]
        if along @ (displacement @ np.nan_to_num(metrics.direction)) < 0:
            along = -along  # major axis pointing the way the oriented direction points
        angle = np.radians(metrics.direction_deg) if np.isfinite(metrics.direction_deg) else 0.0
        rotation = np.array([[np.cos(angle), -np.sin(angle)], [np.sin(angle), np.cos(angle)]])
        drawn = rotation @ np.vstack([along, across])
        axis.axhline(0.0, color="0.6", lw=0.8)
        axis.plot(drawn[0], drawn[1], lw=0.8)
        reach = 1e3 * metrics.amplitude_m
        axis.plot([-reach * np.cos(angle), reach * np.cos(angle)],
                  [-reach * np.sin(angle), reach * np.sin(angle)], "--", lw=0.8, color="C3")
        axis.set_xlim(-limit, limit)
        axis.set_ylim(-limit, limit)
        axis.set_aspect("equal")
        axis.grid(alpha=0.3)
        direction_text = ("-" if not np.isfinite(metrics.direction_deg)
                          else f"{metrics.direction_deg:.2f}°")
        rect_text = "-" if not np.isfinite(metrics.rectilinearity) else f"{metrics.rectilinearity:.2e}"
        axis.set_title(f"y={1e3 * position[1]:.0f} mm, z={1e3 * position[2]:.0f} mm\n"
                       f"A={1e3 * metrics.amplitude_m:.3f} mm, dir {direction_text}, "
                       f"rect {rect_text}", fontsize=8)
        axis.set_xlabel("along the surface line (mm)", fontsize=7)
        axis.set_ylabel("across it, in the plane of motion (mm)", fontsize=7)
        axis.tick_params(labelsize=7)
    spread = result.uniformity
    figure.suptitle("Sifting-surface trajectories, true shape in their planes of motion, major "
                    "axis (dashed) at its direction angle to the surface (grey)\namplitude spread "
                    f"{spread['amplitude_spread']:.2e}, direction spread "
                    f"{spread['direction_spread_deg']:.3f}°", fontsize=10)
    figure.tight_layout()
    return _save(figure, path)


def plot_frf(response: frf.FrequencyResponse, path: str | Path, operating_speed_rad_s: float | None = None) -> Path:
    """Steady amplitudes, sifting direction and rectilinearity against shaft speed, with the
    natural frequencies marked.

    Parameters
    ----------
    response : vibsep_core.frf.FrequencyResponse
    path : str or Path
        PNG to write.
    operating_speed_rad_s : float, optional
        Marked as a solid vertical line, rad/s.
    """
    frequency_hz = response.speed_rad_s / (2 * math.pi)
    figure, (top, middle, bottom, shape) = plt.subplots(4, 1, figsize=(10, 13.5), sharex=True)
    for index, name in enumerate(model.FRAME_COORDINATES):
        scale, unit = DISPLAY_UNITS[name]
        target = top if unit == "mm" else middle
        target.semilogy(frequency_hz, np.maximum(scale * np.abs(response.amplitudes[:, index]),
                                                 1e-12), label=SYMBOLS[name])
    top.set_ylabel("translation amplitude (mm)")
    middle.set_ylabel("rotation amplitude (mrad)")
    bottom.semilogy(frequency_hz, 1e3 * response.sifting_amplitude_m.max(axis=1), label="largest")
    bottom.semilogy(frequency_hz, 1e3 * response.sifting_amplitude_m.min(axis=1), label="smallest")
    bottom.set_ylabel("sifting-point amplitude (mm)")
    with np.errstate(all="ignore"):  # speeds where a point stands still give NaN directions
        shape.plot(frequency_hz, np.nanmax(response.sifting_direction_deg, axis=1),
                   label="direction, largest")
        shape.plot(frequency_hz, np.nanmin(response.sifting_direction_deg, axis=1),
                   label="direction, smallest")
    shape.set_ylabel("sifting direction angle (deg)")
    shape.set_xlabel("shaft frequency (Hz)")
    ratio = shape.twinx()
    ratio.plot(frequency_hz, np.nanmax(response.sifting_rectilinearity, axis=1), color="C2",
               lw=1.0, label="rectilinearity, largest")
    ratio.set_ylabel("rectilinearity (minor/major)", color="C2")
    ratio.set_ylim(0.0, 1.0)
    ratio.legend(fontsize=8, loc="upper left")
    for axis in (top, middle, bottom, shape):
        for frequency in response.natural_frequencies_hz:
            if frequency_hz[0] <= frequency <= frequency_hz[-1]:
                axis.axvline(frequency, ls=":", lw=0.9, color="0.4")
        if operating_speed_rad_s is not None:
            axis.axvline(operating_speed_rad_s / (2 * math.pi), lw=1.0, color="C3")
        axis.grid(alpha=0.3, which="both")
        axis.legend(fontsize=8, ncol=3, loc="upper right")
    natural = ", ".join(f"{f:.2f}" for f in response.natural_frequencies_hz)
    figure.suptitle(f"Frequency response of the linearised frame (dotted: natural frequencies "
                    f"{natural} Hz; red: operating speed)", fontsize=10)
    figure.tight_layout()
    return _save(figure, path)


def _read_table(path: str | Path) -> dict[str, FloatArray]:
    path = Path(path)
    if path.suffix == ".parquet":
        import pyarrow.parquet

        table = pyarrow.parquet.read_table(path)
        return {name: np.asarray(table.column(name)) for name in table.column_names}
    import csv

    with path.open(encoding="utf-8", newline="") as stream:
        rows = list(csv.DictReader(stream))
    if not rows:
        raise ValueError(f"table: {path} has no rows")
    return {key: np.array([float(row[key]) for row in rows]) for key in rows[0]}


def plot_sweep_map(table_path: str | Path, varied: list[str], path: str | Path) -> Path:
    """Sifting amplitude and direction over one or two varied parameters of a sweep table.

    Parameters
    ----------
    table_path : str or Path
        Table written by :func:`vibsep_core.sweep.run_sweep`.
    varied : list of str
        One or two varied keys (columns of the table), horizontal axis first.
    path : str or Path
        PNG to write.
    """
    table = _read_table(table_path)
    for key in varied:
        if key not in table:
            raise ValueError(f"varied: {key!r} is not a column of {table_path}")
    quantities = [("sifting_amplitude_mean_m", 1e3, "mean sifting amplitude (mm)"),
                  ("sifting_direction_mean_deg", 1.0, "mean direction angle (deg)")]
    figure, axes = plt.subplots(1, 2, figsize=(12, 4.8))
    if len(varied) == 1:
        order = np.argsort(table[varied[0]])
        for axis, (column, scale, label) in zip(axes, quantities, strict=True):
            axis.plot(table[varied[0]][order], scale * table[column][order], "o-", ms=3)
            axis.set_xlabel(f"{varied[0]} ({unit(varied[0])})")
            axis.set_ylabel(label)
            axis.grid(alpha=0.3)
    elif len(varied) == 2:
        xs, ys = np.unique(table[varied[0]]), np.unique(table[varied[1]])
        for axis, (column, scale, label) in zip(axes, quantities, strict=True):
            grid = np.full((len(ys), len(xs)), np.nan)
            grid[np.searchsorted(ys, table[varied[1]]), np.searchsorted(xs, table[varied[0]])] = (
                scale * table[column])
            mesh = axis.pcolormesh(xs, ys, grid, shading="nearest", cmap="viridis")
            figure.colorbar(mesh, ax=axis, label=label)
            axis.set_xlabel(f"{varied[0]} ({unit(varied[0])})")
            axis.set_ylabel(f"{varied[1]} ({unit(varied[1])})")
    else:
        raise ValueError(f"varied: give one or two keys (got {len(varied)})")
    figure.suptitle(f"Sweep {Path(table_path).name}: {len(table['case_id'])} cases", fontsize=10)
    figure.tight_layout()
    return _save(figure, path)


def plot_run(trajectory: Trajectory, directory: str | Path, sifting_x: float | None = None) -> list[Path]:
    """All pictures of one run: time history, spectra, sifting trajectories, FRF.

    Parameters
    ----------
    trajectory : vibsep_core.integrate.Trajectory
    directory : str or Path
        Folder for ``time_history.png``, ``spectra.png``, ``sifting.png`` and ``frf.png`` (the
        frame's FRF with the shafts at ``gear_phase_error``), and for a self-synchronised run
        ``synchronisation.png`` (phase difference and both speeds against time).
    sifting_x : float, optional
        Frame x of the sifting-surface plane, m (default ``x_1``).

    Returns
    -------
    list of Path
        The files written.
    """
    directory = Path(directory)
    surface = model.default_sifting_grid(trajectory.params, sifting_x)
    response = frf.frequency_response(trajectory.params, variant=trajectory.variant,
                                      local_points=surface)
    natural = response.natural_frequencies_hz
    written = [
        plot_time_history(trajectory, directory / "time_history.png"),
        plot_spectra(trajectory, directory / "spectra.png", natural),
        plot_sifting(sifting.analyse(trajectory, surface), directory / "sifting.png"),
        plot_frf(response, directory / "frf.png", steady.mean_speed(trajectory)),
    ]
    if trajectory.self_synchronised:
        written.append(plot_synchronisation(trajectory, directory / "synchronisation.png"))
    return written


def varied_keys(table_path: str | Path) -> list[str]:
    """The varied parameters of a sweep table: its columns between ``case_id`` and the results."""
    table = _read_table(table_path)
    columns = list(table)
    return columns[columns.index("case_id") + 1:columns.index("mean_speed_rad_s")]


def plot_synchronisation(trajectory: Trajectory, path: str | Path) -> Path:
    """Phase difference ``phi_1 - phi_2``, both shaft speeds and both motor torques against time
    (self-synchronised run)."""
    figure, (phase_axis, speed_axis, torque_axis) = plt.subplots(3, 1, figsize=(10, 8), sharex=True)
    delta = trajectory.phase_difference
    # Wrapped about the phase at the end, so that a lock near +-180 deg draws as one line.
    end = float(np.angle(np.exp(1j * delta[-max(1, delta.size // 10):]).mean()))
    centre = 90.0 * round(math.degrees(end) / 90.0)
    phase_axis.plot(trajectory.t, centre + np.degrees(np.angle(np.exp(1j * (delta - math.radians(centre))))),
                    lw=0.8)
    phase_axis.set_ylabel(r"$\delta = \varphi_1 - \varphi_2$ (deg, wrapped)")
    phase_axis.set_ylim(centre - 185, centre + 185)
    phase_axis.set_yticks(np.arange(centre - 180, centre + 181, 90))
    phase_axis.grid(alpha=0.3)
    for index, label in ((6, r"shaft 1 $\dot\varphi_1$"), (7, r"shaft 2 $\dot\varphi_2$")):
        speed_axis.plot(trajectory.t, trajectory.qd[:, index], lw=0.8, label=label)
    speed_axis.plot(trajectory.t, trajectory.setpoint, lw=0.8, ls="--", label="motor 1 setpoint")
    if trajectory.setpoint_2 is not None:
        speed_axis.plot(trajectory.t, trajectory.setpoint_2, lw=0.8, ls=":", label="motor 2 setpoint")
    speed_axis.set_ylabel("shaft speed (rad/s)")
    speed_axis.legend(loc="lower right", fontsize=8)
    speed_axis.grid(alpha=0.3)
    # Averaged over a revolution at the final speed: the eccentrics' weight makes the torques
    # ripple by more than their steady mean.
    spacing = float(trajectory.t[1] - trajectory.t[0])
    window = max(1, round(2 * math.pi / (max(float(trajectory.qd[-1, 6]), 1e-3) * spacing)))
    kernel = np.ones(window) / window
    window = min(window, trajectory.t.size)
    centred = trajectory.t[window // 2:window // 2 + trajectory.t.size - window + 1]
    shown = []
    for torque, label in ((trajectory.torque, "motor 1"), (trajectory.torque_2, "motor 2")):
        if torque is not None:
            mean = np.convolve(torque, kernel, mode="valid")
            torque_axis.plot(centred, mean, lw=1.0, label=label)
            shown.append(mean[mean.size // 2:])
    values = np.concatenate(shown)
    margin = 0.2 * max(float(np.ptp(values)), 1e-3)
    torque_axis.set_ylim(float(values.min()) - margin, float(values.max()) + margin)
    torque_axis.set_ylabel("motor torque (N m), mean\nover a revolution")
    torque_axis.set_xlabel("time (s)")
    torque_axis.legend(loc="upper right", fontsize=8)
    torque_axis.grid(alpha=0.3)
    figure.suptitle(f"Self-synchronisation of the two exciters ({trajectory.variant} model)")
    figure.tight_layout()
    return _save(figure, path)


def plot_sync_check(check: dict[str, Any], path: str | Path) -> Path:
    """``vibsep sync``'s picture: capture torque and stable phase against shaft frequency, and
    the averaged phase equation at the running speed (the torque difference ``D(delta)`` the
    motors' mismatch must meet, with its stable and unstable points)."""
    from .synchronisation import Interaction

    curve = check["curve"]
    hz = np.asarray(curve["speed_rad_s"]) / (2 * math.pi)
    stable = np.array([math.nan if v is None else v for v in curve["stable_phase_difference_rad"]])
    figure, axes = plt.subplots(3, 1, figsize=(10, 10))
    axes[0].semilogy(hz, curve["capture_torque_nm"], lw=1.2)
    axes[0].set_ylabel(r"capture torque $T_c$ (N m)")
    axes[1].plot(hz, np.degrees(stable), ".", ms=3)
    axes[1].set_ylabel(r"stable $\delta^*$ (deg)")
    axes[1].set_ylim(-185, 185)
    axes[1].set_yticks(range(-180, 181, 90))
    for axis in axes[:2]:
        for frequency in check["natural_frequencies_hz"]:
            axis.axvline(frequency, color="0.6", lw=0.8, ls=":")
        axis.axvline(check["frequency_hz"], color="C3", lw=1.0, ls="--")
        axis.grid(alpha=0.3)
        axis.set_xlim(hz[0], hz[-1])
    axes[1].set_xlabel("shaft frequency (Hz); dotted: natural frequencies, dashed: running speed")
    interaction = Interaction(**check["interaction"])
    delta = np.linspace(-math.pi, math.pi, 721)
    axes[2].plot(np.degrees(delta), interaction.difference(delta), lw=1.2, label=r"$D(\delta) = P_1 - P_2$")
    axes[2].axhline(check["torque_mismatch_nm"], color="C1", lw=1.0, ls="--",
                    label=r"motor mismatch $L_1 - L_2$")
    phase = check["stable_phase_difference_rad"]
    if phase is not None:
        axes[2].plot(math.degrees(phase), interaction.difference(phase), "o", color="C2", label="stable lock")
        unstable = math.remainder(math.pi - 2 * interaction.angle - phase, 2 * math.pi)
        axes[2].plot(math.degrees(unstable), interaction.difference(unstable), "o", mfc="none", color="C3",
                     label="unstable")
    axes[2].set_xlabel(r"phase difference $\delta$ (deg)")
    axes[2].set_ylabel("torque (N m)")
    axes[2].set_xticks(range(-180, 181, 45))
    axes[2].legend(loc="upper right", fontsize=8)
    axes[2].grid(alpha=0.3)
    figure.suptitle(f"Self-synchronisation check at {check['frequency_hz']:.2f} Hz: "
                    + (f"locks at {math.degrees(phase):.1f} deg" if phase is not None else "no lock"))
    figure.tight_layout()
    return _save(figure, path)


def plot_coastdown(trajectory: Trajectory, switch_off_s: float, natural_frequencies_hz: Iterable[float],
                   path: str | Path) -> Path:
    """A run-up and coast-down: shaft speed against time, and the frame's motion against the
    shaft frequency in the coast (the passage through the resonances, natural frequencies marked).

    Parameters
    ----------
    trajectory : vibsep_core.integrate.Trajectory
        The whole run (:func:`vibsep_core.runup.simulate_coastdown`).
    switch_off_s : float
        When the motor was switched off, s.
    natural_frequencies_hz : iterable of float
        The frame's natural frequencies, Hz.
    path : str or Path
        PNG to write.
    """
    coast = trajectory.t >= switch_off_s
    shaft_hz = trajectory.qd[:, 6] / (2 * math.pi)
    excursion = trajectory.q[:, :6] - trajectory.q[0, :6]
    shown = [name for index, name in enumerate(model.FRAME_COORDINATES)
             if np.max(np.abs(excursion[:, index])) > 0.01 * np.max(np.abs(excursion[:, :3 if index < 3 else 6]))]
    figure, axes = plt.subplots(1 + len(shown), 1, figsize=(10, 2.2 * (1 + len(shown)) + 0.6))
    axes[0].plot(trajectory.t, trajectory.qd[:, 6], lw=1.0)
    axes[0].axvline(switch_off_s, color="k", lw=0.8, ls="--", label="motor off")
    axes[0].set_xlabel("time (s)")
    axes[0].set_ylabel("shaft speed (rad/s)")
    axes[0].legend(loc="upper right", fontsize=8)
    axes[0].grid(alpha=0.3)
    natural = [float(f) for f in natural_frequencies_hz if f < np.max(shaft_hz[coast])]
    for axis, name in zip(axes[1:], shown, strict=True):
        index = model.FRAME_COORDINATES.index(name)
        scale, display = DISPLAY_UNITS[name]
        axis.plot(shaft_hz[coast], scale * excursion[coast, index], lw=0.4)
        for frequency in natural:
            axis.axvline(frequency, color="tab:red", lw=0.7, ls=":")
        axis.set_ylabel(f"{SYMBOLS[name]} ({display})")
        axis.invert_xaxis()  # the coast runs from high to low speed: read left to right
        axis.grid(alpha=0.3)
    axes[-1].set_xlabel("shaft frequency in the coast (Hz; dotted: natural frequencies)")
    figure.suptitle(f"Run-up and coast-down ({trajectory.variant} model)")
    figure.tight_layout()
    return _save(figure, path)
