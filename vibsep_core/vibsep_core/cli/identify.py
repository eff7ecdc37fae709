"""``vibsep identify REC``: natural frequencies and damping of the frame from a run-up or coast-down.

``REC`` is a rosbag2 bag (its ``sensors/<name>/imu`` and ``shafts/joint_states``) or, with
``--channels MAP``, a plant's CSV or WAV recording with a speed channel (a tachometer's pulses or
an rpm signal). The computation is :func:`vibsep_core.identify.identify`; the Bode plot is
:func:`vibsep_core.passage_plots.plot_bode`.
"""

from __future__ import annotations

import argparse
import importlib
import json
import math
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from ..identify import Passage


def add_parser(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add the ``identify`` subcommand to the ``vibsep`` command line."""
    parser = subparsers.add_parser(
        "identify", help="natural frequencies and damping ratios of the frame from a recorded run-up or coast-down",
        description="Fit the transient of a recorded speed passage: the frame's modes with their uncertainties, "
                    "and the speed-synchronous amplitude and phase of every channel against speed (Bode plot).")
    add_recording_arguments(parser, "REC")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--plot", metavar="DIR", default=None, help="write bode.png into DIR")
    parser.set_defaults(handler=run)


def add_recording_arguments(parser: argparse.ArgumentParser, metavar: str, many: bool = False) -> None:
    """The recording arguments ``identify`` and ``calibrate`` share."""
    parser.add_argument("recordings" if many else "recording", metavar=metavar, nargs="+" if many else None,
                        help="rosbag2 directory or .mcap file; with --channels a CSV or WAV recording")
    parser.add_argument("--channels", metavar="MAP", default=None,
                        help="channel map (YAML) of CSV or WAV recordings, with a speed channel")
    parser.add_argument("--namespace", default=None, metavar="NS",
                        help="whose sensors, when a bag holds several machines")


def load_passage(path: str, channels: str | None, namespace: str | None) -> Passage:
    """A recording as a :class:`vibsep_core.identify.Passage`; ValueError for anything unusable."""
    from ..identify import passage_from_sensors

    if channels is None:
        try:
            reader = importlib.import_module("vibsep_ros.cli.identify")
        except ImportError as error:
            raise ValueError(f"reading a bag needs the vibsep_ros package ({error}); source launch_scripts/env.sh "
                             "first, or give a CSV or WAV recording with --channels") from error
        passage: Passage = reader.read_passage(path, namespace)
        return passage
    if namespace is not None:
        raise ValueError("--namespace: a recording read through --channels has one machine")
    from ..channel_map import load_channel_map
    from ..recordings import read_recording

    recording = read_recording(path, load_channel_map(channels))
    shaft = recording.shaft
    return passage_from_sensors(recording.stamps_ns, recording.acceleration, recording.names,
                                None if shaft is None else shaft.stamps_ns, None if shaft is None else shaft.angle)


def run(args: argparse.Namespace) -> int:
    """Execute ``vibsep identify``."""
    from ..identify import identify

    passage = load_passage(args.recording, args.channels, args.namespace)
    result = identify(passage)
    written = []
    if args.plot is not None:
        from ..passage_plots import plot_bode  # matplotlib only when drawing

        written.append(str(plot_bode(result, Path(args.plot) / "bode.png")))
    if args.json:
        print(json.dumps(result.as_dict() | {"written": written}))
        return 0
    low, high = result.speed_range_rad_s
    print(f"passage from {low:.2f} to {high:.2f} rad/s ({low * 30 / math.pi:.0f} to {high * 30 / math.pi:.0f} rpm), "
          f"{len(passage.channels)} channels, relative residual {result.residual:.3g}")
    for index, mode in enumerate(result.modes, start=1):
        print(f"mode {index}: {mode.frequency_hz:.4f} \u00b1 {mode.frequency_hz_std:.4f} Hz, damping ratio "
              f"{mode.damping_ratio:.4f} \u00b1 {mode.damping_ratio_std:.4f}")
    peaks = ", ".join(f"{peak:.3f}" for peak in sorted(result.track.peaks_hz()))
    print(f"quasi-steady Bode peaks (not the natural frequencies): {peaks or 'none'} Hz")
    for path in written:
        print(f"wrote {path}")
    return 0
