"""Child processes that do not outlive the process that started them (Linux)."""

import ctypes
import signal

PR_SET_PDEATHSIG = 1  # linux/prctl.h
# Resolved at import, before any fork: a parent may have DDS threads, and a child between fork
# and exec should not need the dynamic loader's lock.
_PRCTL = ctypes.CDLL(None, use_errno=True).prctl


def stop_with_parent(signal_number: int = signal.SIGINT) -> None:
    """In a child: get ``signal_number`` when the parent dies (``preexec_fn`` of Popen).

    Children started in their own sessions (the supervisor's nodes, the visualizer's Rerun
    server) would otherwise keep running after their parent was killed, and a sweep's pool
    workers (which ignore SIGINT: pass SIGTERM) would wait forever on a queue whose other
    end their siblings keep open.
    """
    if _PRCTL(PR_SET_PDEATHSIG, signal_number, 0, 0, 0) != 0:
        raise OSError(ctypes.get_errno(), 'prctl(PR_SET_PDEATHSIG) failed')
