"""The serve sink's rerun server dies with the visualizer, even when the visualizer is SIGKILLed."""

import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

START_TIMEOUT_S = 60.0
EXIT_TIMEOUT_S = 15.0


def _free_port():
    with socket.socket() as probe:
        probe.bind(('127.0.0.1', 0))
        return probe.getsockname()[1]


def _children(pid):
    """``{child pid: command name}`` of ``pid`` (from /proc)."""
    found = {}
    for stat in Path('/proc').glob('[0-9]*/stat'):
        try:
            text = stat.read_text()
        except OSError:  # gone meanwhile
            continue
        name, fields = text[text.index('(') + 1:text.rindex(')')], text[text.rindex(')') + 2:].split()
        if int(fields[1]) == pid:
            found[int(stat.parent.name)] = name
    return found


def _running(pid):
    """Whether ``pid`` exists and is not a zombie."""
    try:
        text = Path(f'/proc/{pid}/stat').read_text()
    except OSError:
        return False
    return text[text.rindex(')') + 2] != 'Z'


def test_serve_sink_server_exits_when_the_visualizer_is_killed(domain_id):
    grpc_port, web_port = _free_port(), _free_port()
    visualizer = subprocess.Popen(
        [sys.executable, '-m', 'vibsep_ros.nodes.visualizer', '--ros-args', '-p', 'sink:=serve',
         '-p', f'grpc_port:={grpc_port}', '-p', f'web_port:={web_port}'],
        env=dict(os.environ, ROS_DOMAIN_ID=str(domain_id)), stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE, text=True)
    server = None
    try:
        deadline = time.monotonic() + START_TIMEOUT_S
        # The visualizer connects to its server only once it accepts connections.
        while server is None:
            assert visualizer.poll() is None, visualizer.stderr.read()
            assert time.monotonic() < deadline, 'no rerun server started'
            servers = [pid for pid, name in _children(visualizer.pid).items() if name == 'rerun']
            if servers:
                with socket.socket() as probe:
                    if probe.connect_ex(('127.0.0.1', grpc_port)) == 0:
                        server = servers[0]
            time.sleep(0.1)  # polling /proc and a port: nothing to wait on
        visualizer.send_signal(signal.SIGKILL)
        visualizer.wait(timeout=EXIT_TIMEOUT_S)
        deadline = time.monotonic() + EXIT_TIMEOUT_S
        while _running(server):
            assert time.monotonic() < deadline, f'rerun server {server} outlived its visualizer'
            time.sleep(0.05)
    finally:
        if visualizer.poll() is None:
            visualizer.kill()
            visualizer.wait()
        if server is not None and _running(server):
            os.kill(server, signal.SIGKILL)
