"""Where a live Rerun recording goes: a file, a viewer started or running, or a web viewer."""

import importlib.util
import os
import re
import signal
import socket
import subprocess
import time
from pathlib import Path
from typing import Any

import rerun as rr

from vibsep_core.processes import stop_with_parent
from vibsep_ros.bag.writer import open_recording_file

SINKS = ('file', 'spawn', 'connect', 'serve')
SERVER_START_S = 15.0  # s a started rerun server may take to accept connections


def live_recording(namespace: str) -> rr.RecordingStream:
    """The live recording of the twin in ``namespace`` (application ``vibsep``), no sink yet.

    The visualizer creates it here rather than importing the SDK itself: this package's
    ``__init__`` sets the SDK's allocator option before the SDK loads.
    """
    return rr.RecordingStream('vibsep', recording_id=f'live:{namespace}')


def open_sink(recording: rr.RecordingStream, sink: str, *, output: str, connect_url: str,
              grpc_port: int, web_port: int,
              bind: str = '127.0.0.1') -> tuple[str, subprocess.Popen[bytes] | None]:
    """Send a recording to one of :data:`SINKS`.

    Parameters
    ----------
    recording : rerun.RecordingStream
        The recording, not yet attached to a sink.
    sink : str
        ``file`` (headless, the ``.rrd`` at ``output``), ``spawn`` (start a native viewer),
        ``connect`` (a running viewer at ``connect_url``) or ``serve`` (gRPC server on
        ``grpc_port`` plus the web viewer on ``web_port``, listening on ``bind``).
    output : str
        ``.rrd`` file of the ``file`` sink.
    connect_url : str
        gRPC URL of the viewer of the ``connect`` sink.
    grpc_port, web_port : int
        Ports of the ``serve`` sink.
    bind : str
        Address the ``serve`` sink listens on (default this host only).

    Returns
    -------
    description : str
        Where the recording goes, for the log.
    server : subprocess.Popen or None
        The ``serve`` sink's server process, to stop with :func:`stop_server`.

    Raises
    ------
    ValueError
        If ``sink`` is not one of :data:`SINKS`.
    OSError
        If the server does not start (port taken, ``rerun`` missing).
    """
    if sink not in SINKS:
        raise ValueError(f'sink: must be one of {SINKS} (got {sink!r})')
    if sink == 'file':
        _save(recording, output)
        return f'writing {output}', None
    if sink == 'spawn':
        recording.spawn()
        return 'spawned a viewer', None
    if sink == 'connect':
        recording.connect_grpc(connect_url)
        return f'connected to {connect_url}', None
    server = start_server(bind, grpc_port, web_port)
    url = f'rerun+http://127.0.0.1:{grpc_port}/proxy' if bind in ('0.0.0.0', '::') else \
        f'rerun+http://{bind}:{grpc_port}/proxy'
    recording.connect_grpc(url)
    return f'web viewer on http://{bind}:{web_port} (data {url})', server


def start_server(bind: str, grpc_port: int, web_port: int,
                 timeout: float = SERVER_START_S) -> subprocess.Popen[bytes]:
    """Start ``rerun --serve-web`` listening on ``bind``; returns once it accepts connections.

    The SDK's ``serve_grpc`` and ``serve_web_viewer`` (rerun-sdk 0.41) listen on every
    address and take no bind address; the ``rerun`` executable does (``--bind``).
    """
    command = [_rerun_executable(), '--serve-web',
               '--bind', bind, '--port', str(grpc_port), '--web-viewer-port', str(web_port)]
    # Its own process group: a ``rerun`` wrapper script runs the binary as a child, and both
    # are stopped together. It gets SIGINT when this process dies, even by SIGKILL (the
    # supervisor's prctl helper; the signal follows the thread that started it, which is the
    # node's main thread).
    server = subprocess.Popen(command, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                              stderr=subprocess.PIPE, start_new_session=True,
                              preexec_fn=stop_with_parent)
    host = '127.0.0.1' if bind in ('0.0.0.0', '::') else bind
    deadline = time.monotonic() + timeout
    while True:
        if server.poll() is not None:
            error = server.stderr.read() if server.stderr is not None else b''
            reason = error.decode(errors='replace').strip().splitlines()
            raise OSError(f'serve sink: rerun --serve-web on {bind}:{grpc_port} exited '
                          f'({reason[-1] if reason else f"code {server.returncode}"})')
        try:
            with socket.create_connection((host, grpc_port), timeout=0.2):
                return server
        except OSError:
            if time.monotonic() > deadline:
                stop_server(server)
                raise OSError(f'serve sink: rerun --serve-web on {bind}:{grpc_port} did not '
                              f'accept connections within {timeout:g} s') from None
            time.sleep(0.05)  # polling a port: nothing to wait on


def unused_path(path: str | os.PathLike[str]) -> Path:
    """``path``, or if a non-empty file is there, the first free ``<stem>.<n><suffix>`` beside it.

    A live recording started again with the same output (a restarted visualizer) must not
    truncate the one before it.
    """
    path = Path(path)
    candidate, number = path, 0
    while candidate.exists() and candidate.stat().st_size > 0:
        number += 1
        candidate = path.with_name(f'{path.stem}.{number}{path.suffix}')
    return candidate


def _save(recording: rr.RecordingStream, path: str | Path) -> None:
    """``recording.save(path)`` into a file created 0644 (the SDK's would follow the umask)."""
    open_recording_file(path, 'wb').close()
    recording.save(path)


def _rerun_executable() -> str:
    """The viewer binary the SDK ships (waited for directly), else ``rerun`` on the PATH."""
    spec = importlib.util.find_spec('rerun_cli')
    if spec is not None and spec.origin:
        binary = Path(spec.origin).with_name('rerun')
        if binary.is_file():
            return str(binary)
    return 'rerun'


def stop_server(server: subprocess.Popen | None) -> None:
    """Stop a server of :func:`start_server` and its children (SIGTERM, then SIGKILL)."""
    if server is None:
        return
    try:
        os.killpg(server.pid, signal.SIGTERM)
        server.wait(timeout=5)
    except subprocess.TimeoutExpired:
        os.killpg(server.pid, signal.SIGKILL)
        server.wait()
    except ProcessLookupError:
        server.wait()  # the group is gone already


class RrdSegments:
    """The file sink cut into segments ``<stem>_0000.rrd``, ``<stem>_0001.rrd`` ...

    A recording left running grows about 10 MB a minute; cut into segments, the oldest ones
    are deleted once all of them hold more than ``retain_bytes`` or a segment was closed more
    than ``retain_duration`` seconds ago. The segment being written is never deleted. Each
    segment is a whole recording of its samples: the caller logs the static data (geometry)
    again after :meth:`next_segment`. The blueprint goes into the first segment only and
    into :attr:`blueprint_path` (``<stem>.rbl``, never deleted): rerun-sdk 0.41 keeps about
    600 KiB of every blueprint it builds, so one per segment would grow the process without
    bound (:class:`vibsep_ros.viz.scene.SeparatorScene`, ``blueprint_file``).

    Segments already in the folder (a visualizer restarted by ``twin.sh --respawn``, or a twin
    run again into the same ``--out``) are kept: numbering continues after the highest one, and
    they count toward the limits, oldest first, as closed when their file was last written.

    Parameters
    ----------
    recording : rerun.RecordingStream
        The recording, not yet attached to a sink.
    output : str or Path
        ``.rrd`` path the segment names derive from.
    segment_duration : float
        Wall-clock seconds per segment (> 0).
    retain_bytes : int
        Bytes all segments may hold (0: no limit).
    retain_duration : float
        Seconds a closed segment is kept (0: no limit).

    Raises
    ------
    ValueError
        On a non-positive segment duration or a negative limit.
    """

    def __init__(self, recording: rr.RecordingStream, output: str | os.PathLike[str], *,
                 segment_duration: float, retain_bytes: int = 0, retain_duration: float = 0.0) -> None:
        if not segment_duration > 0:
            raise ValueError(f'segment_duration: must be > 0 s (got {segment_duration})')
        if retain_bytes < 0 or not retain_duration >= 0:
            raise ValueError(f'retain_bytes, retain_duration: must be >= 0 (got {retain_bytes} '
                             f'bytes, {retain_duration} s)')
        self.recording = recording
        self._output = Path(output)
        self.blueprint_path = self._output.with_suffix('.rbl')
        self._segment_s = float(segment_duration)
        self._retain_bytes = int(retain_bytes)
        self._retain_s = float(retain_duration)
        # [path, monotonic time it was closed (None: open)], oldest first.
        self.segments: list[list[Any]] = []
        pattern = re.compile(rf'{re.escape(self._output.stem)}_(\d{{4,}})'
                             rf'{re.escape(self._output.suffix)}')
        earlier = sorted((int(match.group(1)), path) for path in self._output.parent.glob('*')
                         if (match := pattern.fullmatch(path.name)))
        now, wall_now = time.monotonic(), time.time()
        for _, path in earlier:
            self.segments.append([path, now - max(0.0, wall_now - path.stat().st_mtime)])
        self._opened = earlier[-1][0] + 1 if earlier else 0
        self._open()
        self._drop_oldest()

    def _path(self, number: int) -> Path:
        return self._output.with_name(f'{self._output.stem}_{number:04d}{self._output.suffix}')

    def _open(self) -> None:
        path = self._path(self._opened)
        _save(self.recording, path)
        self.segments.append([path, None])
        self._opened += 1
        self._opened_at = time.monotonic()

    def _drop_oldest(self) -> None:
        """Delete the oldest closed segments while the kept ones exceed a limit."""
        now = time.monotonic()
        while len(self.segments) > 1:
            path, closed_at = self.segments[0]
            total = sum(p.stat().st_size for p, _ in self.segments if p.exists())
            if not ((self._retain_s and now - closed_at > self._retain_s) or
                    (self._retain_bytes and total > self._retain_bytes)):
                break
            path.unlink(missing_ok=True)
            self.segments.pop(0)

    def due(self) -> bool:
        """Whether the open segment has lasted ``segment_duration``."""
        return time.monotonic() - self._opened_at >= self._segment_s

    def next_segment(self) -> Path:
        """Close the open segment, start the next one and delete the oldest beyond the limits.

        Returns
        -------
        Path
            The new segment's file.
        """
        self.recording.flush()
        self.segments[-1][1] = time.monotonic()
        self._open()
        self._drop_oldest()
        return self.segments[-1][0]
