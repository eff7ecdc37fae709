"""The bag tools on damaged files: ``vibsep replay``, ``vibsep rerun`` and ``vibsep bag repair``
on cut, zero-filled and random-byte bags end with exit 0 or with one line and exit 2 -- never a
traceback, never a hang -- and leave the input as it was, except ``bag repair``, which keeps
the original beside the repaired file.

Damage is drawn by hypothesis (derandomized: every run tries the same files); each tool runs
as a process with a timeout.
"""

import hashlib
import os
import subprocess
import sys
from pathlib import Path

from hypothesis import HealthCheck, example, given, settings, strategies as st
from rclpy.serialization import serialize_message
from std_msgs.msg import Float64

from vibsep_ros.bag.writer import BagWriter

TOPIC = '/vibsep/frame/x'
T0 = 1_700_000_000_000_000_000
TOOL_TIMEOUT_S = 60
TOOLS = {
    'replay': ['replay', '--rate', '1000'],
    'rerun': ['rerun', '-o', '{out}/out.rrd'],
    'repair': ['bag', 'repair'],
}


def _write_bag(directory):
    """A small finished bag of 400 messages in several chunks."""
    with BagWriter(directory, chunk_size=2048) as writer:
        writer.add_topic(TOPIC, 'std_msgs/msg/Float64')
        for i in range(400):
            writer.write(TOPIC, serialize_message(Float64(data=float(i))), T0 + i * 5_000_000)
    return directory / f'{directory.name}_0.mcap'


@st.composite
def damages(draw):
    """(kind, start fraction, length fraction) of a damage to the bag's .mcap file."""
    kind = draw(st.sampled_from(['cut', 'zeros', 'random', 'all random', 'all zeros', 'empty']))
    return kind, draw(st.floats(0.0, 1.0)), draw(st.floats(0.0, 0.5)), draw(st.binary(
        min_size=64, max_size=64))


def _damage(path, kind, start, length, noise):
    data = bytearray(path.read_bytes())
    begin = int(start * len(data))
    size = max(1, int(length * len(data)))
    if kind == 'cut':
        data = data[:begin]
    elif kind == 'zeros':
        data[begin:begin + size] = bytes(len(data[begin:begin + size]))
    elif kind == 'random':
        data[begin:begin + size] = (noise * (size // len(noise) + 1))[:len(data[begin:begin + size])]
    elif kind == 'all random':
        data = bytearray((noise * (len(data) // len(noise) + 1))[:len(data)])
    elif kind == 'all zeros':
        data = bytearray(len(data))
    else:
        data = bytearray()
    path.write_bytes(bytes(data))


def _digests(directory):
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(Path(directory).iterdir()) if p.is_file()}


def _run_all(domain_id, bag, out):
    """Start every tool on its own copy of ``bag`` at once (two cores); their results."""
    processes = {}
    for name, arguments in TOOLS.items():
        arguments = [a.format(out=out / name) for a in arguments]
        (out / name).mkdir()
        processes[name] = subprocess.Popen(
            [sys.executable, '-m', 'vibsep_core.cli', *arguments, str(bag[name])],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
            env=dict(os.environ, ROS_DOMAIN_ID=str(domain_id)))
    results = {}
    for name, process in processes.items():
        try:
            stdout, stderr = process.communicate(timeout=TOOL_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            for other in processes.values():
                other.kill()
            raise AssertionError(f'vibsep {name} still running after {TOOL_TIMEOUT_S} s') from None
        results[name] = process.returncode, stdout, stderr
    return results


@settings(max_examples=6, derandomize=True, deadline=None, database=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(damage=damages())
@example(damage=('cut', 0.5, 0.0, bytes(64)))  # a killed recorder: repaired, original kept
@example(damage=('zeros', 0.515625, 0.0, bytes(64)))  # a bad chunk: rerun stopped midway
def test_damaged_bag_is_refused_in_one_line_or_read_and_never_changed(domain_id, tmp_path_factory, damage):
    root = tmp_path_factory.mktemp('garbage')
    bags = {}
    for name in TOOLS:
        bags[name] = root / f'{name}_bag'
        _damage(_write_bag(bags[name]), *damage)
    before = {name: _digests(bag) for name, bag in bags.items()}
    results = _run_all(domain_id, bags, root)
    for name, (code, _, stderr) in results.items():
        assert 'Traceback' not in stderr, (name, damage, stderr)
        assert code in (0, 2), (name, damage, code, stderr)
        if code == 2:
            lines = stderr.strip().splitlines()
            assert len(lines) == 1 and lines[0].startswith('vibsep '), (name, damage, stderr)
    for name in ('replay', 'rerun'):
        assert _digests(bags[name]) == before[name], (name, damage)
        if name == 'rerun' and results[name][0] == 2:
            assert not (root / name / 'out.rrd').exists(), damage
    after = _digests(bags['repair'])
    mcap = next(iter(n for n in before['repair'] if n.endswith('.mcap')))
    if after.get(mcap + '.cut'):  # repaired: the original is kept, byte for byte
        assert after[mcap + '.cut'] == before['repair'][mcap], damage
        assert results['repair'][0] == 0
    else:  # intact or refused: the .mcap file untouched
        assert after[mcap] == before['repair'][mcap], damage


def test_repair_of_a_missing_bag_is_one_line_and_exit_2():
    result = subprocess.run([sys.executable, '-m', 'vibsep_core.cli', 'bag', 'repair',
                             '/nonexistent'], capture_output=True, text=True, timeout=60)
    assert result.returncode == 2
    assert result.stderr.strip().splitlines() == [
        'vibsep bag repair: bag /nonexistent: not a directory with .mcap files']
