"""A twin run recorded by twin.sh: the bag, its summary, the live .rrd, the offline .rrd and
the web viewer showing it."""

import os
import queue
import re
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import yaml
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rerun.chunk import RrdReader
from rosbags.highlevel import AnyReader
from twin_harness import START_TIMEOUT_S, Probe

from vibsep_ros import interface
from vibsep_ros.bag.writer import read_metadata_file
from vibsep_ros.interface import profiles
from vibsep_ros.viz.scene import ENTITY_PATHS, TIMELINE

pytestmark = pytest.mark.twin  # every test here starts whole twins (twin.sh)

REPO = Path(__file__).resolve().parents[2]
RECORDED_S = 4  # s of simulation time both recorders see
STATE_RATE_HZ = 200
NS = interface.DEFAULT_NAMESPACE
# Topics the twin publishes by itself (speed commands need a user), virtual IMUs included.
PUBLISHED = sorted(interface.resolve(NS, t) for t in {**profiles.TOPICS, **profiles.SENSOR_TOPICS}
                   if t not in (interface.SPEED_CMD, *interface.MOTOR_SPEED_CMDS))
CHROMIUM = '/usr/bin/chromium'
CHROMIUM_ARGS = ['--no-sandbox', '--disable-gpu', '--disable-quic', '--no-first-run',
                 '--disable-background-networking', '--disable-component-update',
                 '--disable-sync', '--enable-unsafe-swiftshader', '--use-angle=swiftshader']
BOX_COLOR = np.array([90, 140, 200])


@pytest.fixture(scope='module', autouse=True)
def no_viewer_analytics():
    """The Rerun viewer sends usage events unless disabled: keep all traffic on this host."""
    subprocess.run(['rerun', 'analytics', 'disable'], capture_output=True, timeout=60, check=True)


def _subscribed(probe, node_name):
    """Whether node ``node_name`` (or its batched intake) has subscribed to the twin's poses."""
    infos = probe.node.get_subscriptions_info_by_topic(interface.resolve(NS, interface.FRAME_POSE))
    return any(info.node_name in (node_name, f'{node_name}_intake') for info in infos)


def _poses_shown(probe):
    """Poses the visualizer says it has shown (its /diagnostics), 0 before its first report."""
    status = probe.status('visualizer') or {}
    return int(status.get(f'shown/{interface.FRAME_POSE}', 0))


@pytest.fixture(scope='module')
def run_dir(domain_id, tmp_path_factory):
    """A twin.sh run stopped by Ctrl-C once both recorders have had RECORDED_S of poses.

    The recorders start when the twin is up (the visualizer after the first pose), so on a
    loaded machine a fixed --duration could end before the visualizer subscribed: the run's
    length follows what the recorders have seen instead. A subscription in the graph does not
    say that the simulator's publisher has matched it yet (that discovery can lag by seconds on
    a loaded machine): the visualizer's own count of shown poses does.
    """
    out = tmp_path_factory.mktemp('twin') / 'run'
    log_path = out.parent / 'twin.log'
    with open(log_path, 'wb') as log:
        process = subprocess.Popen(
            ['bash', str(REPO / 'launch_scripts' / 'twin.sh'), '--out', str(out)],
            env=dict(os.environ, ROS_DOMAIN_ID=str(domain_id)), stdout=log, stderr=subprocess.STDOUT,
            stdin=subprocess.DEVNULL, start_new_session=True)
    probe = Probe(domain_id, NS)
    try:
        probe.spin_until(lambda: _subscribed(probe, 'logger') and _poses_shown(probe) > 0,
                         START_TIMEOUT_S, 'the logger to subscribe and the visualizer to show poses')
        first = _poses_shown(probe)
        probe.spin_until(lambda: _poses_shown(probe) - first >= RECORDED_S * STATE_RATE_HZ,
                         START_TIMEOUT_S, f'the visualizer to show {RECORDED_S} s more of poses')
        os.killpg(process.pid, signal.SIGINT)
        code = process.wait(timeout=180)
    finally:
        probe.close()
        if process.poll() is None:
            os.killpg(process.pid, signal.SIGKILL)
            process.wait()
    assert code == 0, log_path.read_text(errors='replace')
    return out


@pytest.fixture(scope='module')
def offline_rrd(run_dir):
    output = run_dir / 'offline.rrd'
    result = subprocess.run(
        [sys.executable, '-m', 'vibsep_core.cli', 'rerun', str(run_dir / 'bag'), '-o',
         str(output)], capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stdout + result.stderr
    return output


def test_bag_holds_every_topic_and_matches_summary_and_metadata(run_dir):
    summary = yaml.safe_load((run_dir / 'bag_summary.yaml').read_text())
    metadata = read_metadata_file(run_dir / 'bag')
    with AnyReader([run_dir / 'bag']) as reader:
        counts = {}
        for connection, _, raw in reader.messages():
            reader.deserialize(raw, connection.msgtype)
            counts[connection.topic] = counts.get(connection.topic, 0) + 1
        reliable = {c.topic for c in reader.connections
                    if c.ext.offered_qos_profiles[0].reliability.name == 'RELIABLE'}
    # Every topic of the twin's own, and besides them the slow ones of later nodes (the
    # monitor's), when they published within the run.
    assert set(PUBLISHED) <= set(counts)
    assert all(t.startswith(NS + '/') for t in set(counts) - set(PUBLISHED))
    # Topics subscribed that sent nothing in the run (the monitor's slow ones) count 0.
    assert counts == {t: v['received'] for t, v in summary['topics'].items() if v['received']}
    assert counts == {t['topic_metadata']['name']: t['message_count']
                      for t in metadata['topics_with_message_count'] if t['message_count']}
    # The simulator's real-time pace depends on the machine's load: just require a stream.
    assert counts[interface.resolve(NS, interface.FRAME_POSE)] > 20
    # Best-effort /clock may drop samples on a loaded machine (and the summary would say so);
    # reliable topics lose none.
    assert interface.CLOCK not in reliable and set(PUBLISHED) - {interface.CLOCK} <= reliable
    assert {t: v['lost'] for t, v in summary['topics'].items() if t in reliable} == \
        {t: 0 for t in reliable}


def test_mcap_decoder_reads_the_same_messages(run_dir):
    metadata = read_metadata_file(run_dir / 'bag')
    decoded = 0
    for name in metadata['relative_file_paths']:
        with open(run_dir / 'bag' / name, 'rb') as stream:
            reader = make_reader(stream, decoder_factories=[DecoderFactory()])
            decoded += sum(1 for _ in reader.iter_decoded_messages())
    assert decoded == metadata['message_count']


def _live_segments(run_dir):
    """The visualizer's .rrd segments (twin.yaml cuts the recording: twin_0000.rrd ...)."""
    segments = sorted(run_dir.glob('twin_*.rrd'))
    assert segments and not (run_dir / 'twin.rrd').exists(), sorted(run_dir.iterdir())
    return segments


def _rrd_chunks(paths):
    chunks = [c for path in paths for c in RrdReader(path).stream()]
    return [c for c in chunks if not c.is_static], {c.entity_path for c in chunks}


@pytest.mark.parametrize('which', ['live', 'offline'])
def test_rrd_verifies_and_has_the_views_on_one_timeline(run_dir, offline_rrd, which):
    paths = _live_segments(run_dir) if which == 'live' else [offline_rrd]
    for path in paths:
        result = subprocess.run(['rerun', 'rrd', 'verify', str(path)], capture_output=True,
                                text=True, timeout=120)
        assert result.returncode == 0, f'{path}: {result.stdout}{result.stderr}'
    if which == 'live':
        # The layout: in the first segment and in twin.rbl, not in later segments.
        layout = run_dir / 'twin.rbl'
        result = subprocess.run(['rerun', 'rrd', 'verify', str(layout)], capture_output=True,
                                text=True, timeout=120)
        assert result.returncode == 0, f'{layout}: {result.stdout}{result.stderr}'
        assert (len(RrdReader(layout).blueprints()), len(RrdReader(layout).recordings())) == \
            (1, 0)
        assert [len(RrdReader(path).blueprints()) for path in paths] == \
            [1] + [0] * (len(paths) - 1)
    chunks, paths = _rrd_chunks(paths)
    assert {'/' + p for p in ENTITY_PATHS} <= paths
    assert {name for c in chunks for name in c.timeline_names} == {TIMELINE}


def test_offline_shaft_speed_equals_the_bag(run_dir, offline_rrd):
    """Shaft speed in the .rrd, by sim time, equals joint_states velocity[0] in the bag."""
    from_rrd = {}
    for chunk in RrdReader(offline_rrd).stream():
        if chunk.entity_path == '/plots/shaft/speed':
            batch = chunk.to_record_batch()
            for t, value in zip(batch.column(TIMELINE).cast('int64').to_pylist(),
                                batch.column('Scalars:scalars').to_pylist(), strict=True):
                from_rrd[t] = value[0]
    from_bag = {}
    with AnyReader([run_dir / 'bag']) as reader:
        joints = [c for c in reader.connections if c.topic.endswith(interface.JOINT_STATES)]
        for connection, _, raw in reader.messages(connections=joints):
            message = reader.deserialize(raw, connection.msgtype)
            stamp = message.header.stamp.sec * 1_000_000_000 + message.header.stamp.nanosec
            from_bag[stamp] = message.velocity[0]
    assert from_rrd.keys() == from_bag.keys()
    assert [from_rrd[t] for t in sorted(from_rrd)] == [from_bag[t] for t in sorted(from_bag)]
    assert max(from_bag.values()) > 1.0  # the run spun the shafts up


def _free_port():
    with socket.socket() as sock:
        sock.bind(('127.0.0.1', 0))
        return sock.getsockname()[1]


def _shows_the_recording(png):
    """True when the screenshot shows the frame box and plots, not a blank or loading page."""
    from PIL import Image
    pixels = np.asarray(Image.open(png).convert('RGB'), dtype=float).reshape(-1, 3)
    box_share = np.mean(np.linalg.norm(pixels - BOX_COLOR, axis=1) < 40)
    distinct = len(np.unique(pixels.astype(np.uint8), axis=0))
    return box_share > 0.01 and distinct > 200


def _milliseconds_left(deadline: float) -> float:
    """What is left until ``deadline`` (time.monotonic() s), ms, at least 1 s: a Playwright
    timeout."""
    return max(1000.0, 1e3 * (deadline - time.monotonic()))


def test_web_viewer_screenshot_shows_the_recording(run_dir, tmp_path):
    if not os.access(CHROMIUM, os.X_OK):
        pytest.skip(f'{CHROMIUM} missing: run launch_scripts/install_browser.sh')
    from playwright.sync_api import sync_playwright
    web_port, grpc_port = _free_port(), _free_port()
    # Own session: the rerun command is a wrapper that runs the viewer binary as a child.
    server = subprocess.Popen(
        ['rerun', '--serve-web', '--bind', '127.0.0.1', '--web-viewer-port', str(web_port),
         '--port', str(grpc_port), *map(str, _live_segments(run_dir))],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, start_new_session=True)
    # Its output is read by a thread: a readline here would wait for a line without a bound.
    lines = queue.Queue()
    reader = threading.Thread(target=lambda: [lines.put(line) for line in server.stdout], daemon=True)
    reader.start()
    try:
        url = None
        deadline = time.monotonic() + 30
        while url is None:
            remaining = deadline - time.monotonic()
            assert remaining > 0, 'rerun --serve-web printed no URL'
            try:
                match = re.search(r'connect at (http\S+)', lines.get(timeout=remaining))
            except queue.Empty:
                continue
            url = match.group(1) if match else None
        shot = tmp_path / 'web_viewer.png'
        with sync_playwright() as playwright:
            browser = playwright.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
            page = browser.new_page(viewport={'width': 1600, 'height': 900})
            # The loop ends as soon as the recording shows: the bound only has to outlast the
            # slowest start, CPU-bound (the WASM viewer takes ~20 s under a software renderer).
            # Each call may take what is left of it: beside a busy core one screenshot of the
            # starting viewer took longer than Playwright's own 30 s.
            deadline = time.monotonic() + 300
            page.goto(url + '&renderer=webgl', timeout=_milliseconds_left(deadline))
            while True:
                page.wait_for_timeout(3000)
                page.screenshot(path=shot, timeout=_milliseconds_left(deadline))
                if _shows_the_recording(shot) or time.monotonic() > deadline:
                    break
            browser.close()
        shutil.copy(shot, run_dir / 'web_viewer.png')
        assert _shows_the_recording(shot), f'screenshot {shot} shows no recording'
    finally:
        os.killpg(server.pid, signal.SIGKILL)
        server.wait(timeout=10)
        reader.join(timeout=10)
        server.stdout.close()
