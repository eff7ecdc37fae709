"""``vibsep sync``: will the two motors of an ungeared machine synchronise, at which phase, with
which stroke; the design check of the averaged (Blekhman) theory."""

from __future__ import annotations

import argparse
import json
import math
from typing import Any

from .arguments import add_parameter_arguments, params_from_args


def add_parser(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add the ``sync`` subcommand to the ``vibsep`` command line."""
    parser = subparsers.add_parser(
        "sync", help="self-synchronisation of two motors without a gear: phase, stroke, mismatch",
        description="The averaged (Blekhman) theory from the linearised frame's receptances: the "
                    "capture torque between the two exciters, the phase difference they lock into, "
                    "the largest motor mismatch that still locks, the stroke against the geared "
                    "machine's, a tripped motor 2, and the capture torque against speed. The "
                    "machine is the given one run without its gear (drive self_synchronised).")
    add_parameter_arguments(parser)
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--plot", default=None, metavar="FILE.png",
                        help="write the capture torque and stable phase against speed and D(delta)")
    parser.set_defaults(handler=run)


def _stroke_line(label: str, stroke: dict[str, Any] | None) -> str:
    if stroke is None:
        return f"  {label:<17} no lock"
    direction = ", ".join(f"{v:+.3f}" for v in stroke["direction"])
    return (f"  {label:<17} stroke {stroke['stroke_mm']:.4g} mm, working angle "
            f"{stroke['working_angle_deg']:.2f} deg, direction ({direction}) in (x down, y, z)")


def _json_ready(value: Any) -> Any:
    """``value`` with NaN (a point that does not move has no direction) as None: strict JSON."""
    if isinstance(value, float) and math.isnan(value):
        return None
    if isinstance(value, dict):
        return {key: _json_ready(item) for key, item in value.items()}
    if isinstance(value, list):
        return [_json_ready(item) for item in value]
    return value


def run(args: argparse.Namespace) -> int:
    """Execute ``vibsep sync``."""
    from ..synchronisation import design_check

    params = params_from_args(args).replace(drive="self_synchronised")
    check = design_check(params, args.model)
    if args.plot:
        from .. import plots  # matplotlib only for the subcommands that draw

        plots.plot_sync_check(check, args.plot)
    if args.json:
        print(json.dumps(_json_ready(check), allow_nan=False))
        return 0
    phase = check["stable_phase_difference_rad"]
    print(f"model {check['model']}, running speed {check['speed_rad_s']:.3f} rad/s "
          f"({check['frequency_hz']:.3f} Hz) by the averaged theory")
    print(f"capture torque T_c {check['capture_torque_nm']:.4g} N m, offset D_0 "
          f"{check['interaction_offset_nm']:+.3g} N m, motor mismatch L_1 - L_2 {check['torque_mismatch_nm']:+.3g} N m")
    if phase is None:
        print("the motors do NOT lock: their mismatch exceeds the capture torque")
    else:
        print(f"locks at phi_1 - phi_2 = {phase:+.4f} rad ({math.degrees(phase):+.1f} deg)")
    low, high = check["mismatch_range_nm"]
    speed_mismatch = check["max_speed_mismatch_rad_s"]
    print(f"locks for motor torque mismatches L_1 - L_2 in [{low:+.4g}, {high:+.4g}] N m"
          + (f" (no-load speeds within {speed_mismatch:.3g} rad/s)" if speed_mismatch is not None else ""))
    print("stroke at the sifting surface's centre:")
    print(_stroke_line("self-synchronised", check["self_synchronised"]))
    print(_stroke_line("geared", check["geared"]))
    tripped = check["motor_2_tripped"]
    print("motor 2 tripped: shaft 2 " + (
        f"is carried along in step at {tripped['phase_difference_rad']:+.4f} rad, {tripped['speed_rad_s']:.3f} rad/s "
        "(the vibration drives it against its bearings)" if tripped["synchronised"] else "falls out of step"))
    return 0
