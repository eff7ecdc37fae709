"""Where a live Rerun recording goes: a file, a viewer started or running, or a web viewer."""

import rerun as rr

SINKS = ('file', 'spawn', 'connect', 'serve')


def open_sink(recording: rr.RecordingStream, sink: str, *, output: str, connect_url: str,
              grpc_port: int, web_port: int) -> str:
    """Send a recording to one of :data:`SINKS`.

    Parameters
    ----------
    recording : rerun.RecordingStream
        The recording, not yet attached to a sink.
    sink : str
        ``file`` (headless, the ``.rrd`` at ``output``), ``spawn`` (start a native viewer),
        ``connect`` (a running viewer at ``connect_url``) or ``serve`` (gRPC server on
        ``grpc_port`` plus the web viewer on ``web_port``, localhost).
    output : str
        ``.rrd`` file of the ``file`` sink.
    connect_url : str
        gRPC URL of the viewer of the ``connect`` sink.
    grpc_port, web_port : int
        Ports of the ``serve`` sink.

    Returns
    -------
    str
        Where the recording goes, for the log.

    Raises
    ------
    ValueError
        If ``sink`` is not one of :data:`SINKS`.
    """
    if sink not in SINKS:
        raise ValueError(f'sink: must be one of {SINKS} (got {sink!r})')
    if sink == 'file':
        recording.save(output)
        return f'writing {output}'
    if sink == 'spawn':
        recording.spawn()
        return 'spawned a viewer'
    if sink == 'connect':
        recording.connect_grpc(connect_url)
        return f'connected to {connect_url}'
    url = recording.serve_grpc(grpc_port=grpc_port)
    rr.serve_web_viewer(web_port=web_port, open_browser=False, connect_to=url)
    return f'web viewer on http://127.0.0.1:{web_port} (data {url})'
