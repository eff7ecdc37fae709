"""``vibsep calibrate REC... --out machine.yaml``: the nominal machine fitted to its recordings.

Each ``REC`` is a bag or, with ``--channels MAP``, a CSV or WAV recording (one map for all), with
the shaft angle. The computation is :func:`vibsep_core.calibrate.calibrate`; the file written is a
complete parameter file (every key, the ``spec:`` section of ``--config`` kept) that
``--config`` of every ``vibsep`` command and the nodes' ``params_file`` read.
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path
from typing import TYPE_CHECKING

from .arguments import add_parameter_arguments, params_from_args
from .identify import add_recording_arguments, load_passage

if TYPE_CHECKING:
    from ..calibrate import Calibration


def add_parser(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add the ``calibrate`` subcommand to the ``vibsep`` command line."""
    parser = subparsers.add_parser(
        "calibrate", help="fit the nominal machine's mass, springs, damping and unbalance to recordings",
        description="Fit the linear frame model's parameters to recorded coast-downs, run-ups or steady runs, "
                    "holding the rest at --config, and write the calibrated machine's parameter file.")
    add_recording_arguments(parser, "REC", many=True)
    add_parameter_arguments(parser)
    parser.add_argument("--free", metavar="KEY,KEY...", default=None,
                        help="scalar parameters to fit (default: M, k_x, k_y, k_z, b_x, b_y, b_z, y_d)")
    parser.add_argument("--out", required=True, metavar="FILE", help="parameter YAML of the calibrated machine")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.set_defaults(handler=run)


def write_machine(path: str | Path, config: str | None, result: Calibration) -> Path:
    """Write the calibrated machine: every parameter, the nominal file's ``spec:`` section kept."""
    import yaml

    from ..params import read_parameter_file

    document: dict[str, object] = dict(result.params.as_dict())
    if config is not None:
        spec = read_parameter_file(config).get("spec")
        if spec is not None:
            document["spec"] = spec
    path = Path(path)
    fitted = [key for key in result.parameters if key not in result.not_determined]
    held = [key for key in result.not_determined if key not in result.effective]
    header = (f"# Calibrated by vibsep calibrate: fitted {', '.join(fitted) or 'nothing'}"
              + (f"; effective values for the speeds run, not determined: {', '.join(result.effective)}"
                 if result.effective else "")
              + "; every other key is the nominal machine's"
              + (f" (not determined: {', '.join(held)})" if held else "") + ".\n")
    path.write_text(header + yaml.safe_dump(document, sort_keys=False), encoding="utf-8")
    return path


def run(args: argparse.Namespace) -> int:
    """Execute ``vibsep calibrate``."""
    from ..calibrate import DEFAULT_FREE, calibrate
    from ..channel_map import load_channel_map

    nominal = params_from_args(args)
    free = list(DEFAULT_FREE) if args.free is None else [key.strip() for key in args.free.split(",") if key.strip()]
    passages = [load_passage(path, args.channels, args.namespace) for path in args.recordings]
    positions = None if args.channels is None else load_channel_map(args.channels).sensor_positions(nominal)
    result = calibrate(passages, nominal, free, positions=positions, variant=args.model)
    written = write_machine(args.out, args.config, result)
    if args.json:
        print(json.dumps(result.as_dict() | {"written": str(written)}))
        return 0
    print(f"{len(passages)} recording(s), relative residual {result.residual:.3g}")
    for key in free:
        value, std, before = result.parameters[key], result.std[key], getattr(nominal, key)
        change = f"{100 * (value / before - 1):+.1f} % of nominal"
        note = f"{change}; not determined" if key in result.not_determined else change
        shown = f"\u00b1 {std:.4g}" if math.isfinite(std) else ""
        print(f"  {key:>4} = {value:.6g} {shown}  ({note})")
    if result.not_determined:
        print("not determined:")
        for key in result.not_determined:
            print(f"  {key}: {result.why_not_determined[key]}")
    print(f"wrote {written}")
    return 0
