"""``vibsep rerun BAG -o run.rrd``: the live visualizer's views, offline from a recorded bag."""

import argparse
import sys
from pathlib import Path
from typing import Any

import rerun as rr
from tqdm import tqdm

from vibsep_core.exit_codes import EXIT_USAGE
from vibsep_core.params import ParameterError, Params, load_params
from vibsep_core.spec import load_spec
from vibsep_ros.bag.reader import BagReadError, bag_files, iter_decoded_messages, message_count, recorded_namespace
from vibsep_ros.viz.scene import SPECTRUM_COORDINATES, SeparatorScene, log_message

APPLICATION_ID = 'vibsep'


def convert(bag: str | Path, output: str | Path, *, namespace: str | None = None,
            params: Params | None = None, progress: bool = False, **scene_options: Any) -> int:
    """Write the views of a bag's twin topics to an ``.rrd`` file.

    Parameters
    ----------
    bag : str or Path
        Bag directory or ``.mcap`` file.
    output : str or Path
        ``.rrd`` file to write.
    namespace : str, optional
        Twin namespace in the bag (default: the one the logger recorded, else ``/vibsep``).
    params : vibsep_core.params.Params, optional
        Machine geometry (default: the shipped parameters).
    progress : bool
        Show a progress bar on stderr.
    **scene_options
        Passed to :class:`vibsep_ros.viz.scene.SeparatorScene`.

    Returns
    -------
    int
        Number of messages shown.
    """
    files = bag_files(bag)
    total = message_count(files)  # a bag that cannot be read fails before any output exists
    prefix = '/' + (namespace or recorded_namespace(bag)).strip('/') + '/'
    recording = rr.RecordingStream(APPLICATION_ID, recording_id=f'bag:{Path(bag).name}')
    recording.save(output)
    scene = SeparatorScene(recording, params or load_params(), **scene_options)
    shown = 0
    try:
        with tqdm(total=total, unit='msg', disable=not progress,
                  desc='bag -> rrd') as bar:
            for topic, _, message in iter_decoded_messages(files):
                bar.update()
                if topic.startswith(prefix) and log_message(scene, topic[len(prefix):], message):
                    shown += 1
    except BagReadError:  # damaged further in: no half-written recording is left behind
        recording.disconnect()
        Path(output).unlink(missing_ok=True)
        raise
    scene.flush()
    recording.flush()
    recording.disconnect()
    return shown


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``vibsep rerun``; the exit code (:data:`vibsep_core.exit_codes.EXIT_USAGE` for
    a bad argument or an unreadable bag)."""
    parser = argparse.ArgumentParser(prog='vibsep rerun', description=__doc__)
    parser.add_argument('bag', type=Path, help='bag directory (metadata.yaml) or .mcap file')
    parser.add_argument('-o', '--output', type=Path, default=Path('run.rrd'),
                        help='.rrd file to write (default run.rrd)')
    parser.add_argument('--namespace', help='twin namespace in the bag (default: as recorded)')
    parser.add_argument('--config', metavar='FILE', help='parameter YAML for the geometry and, in '
                        'its spec: section, the specification the figures are shown against')
    parser.add_argument('--motion-scale', type=float, default=20.0,
                        help='magnification of the motion in the 3D view (default 20)')
    parser.add_argument('--spectrum-coordinate', choices=SPECTRUM_COORDINATES, default='auto',
                        help='coordinate whose amplitude spectrum is shown (default auto: the '
                             'one that moves most at the spring points)')
    parser.add_argument('--spectrum-window', type=float, default=2.0, metavar='S',
                        help='seconds analysed by the spectrum (default 2)')
    args = parser.parse_args(argv)
    try:
        shown = convert(args.bag, args.output, namespace=args.namespace,
                        params=load_params(args.config), spec=load_spec(args.config),
                        progress=sys.stderr.isatty(),
                        motion_scale=args.motion_scale,
                        spectrum_coordinate=args.spectrum_coordinate,
                        spectrum_window=args.spectrum_window)
    except (BagReadError, ParameterError, ValueError, OSError) as error:
        print(f'vibsep rerun: {error}', file=sys.stderr)
        return EXIT_USAGE
    print(f'{args.output}: {shown} messages from {args.bag}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
