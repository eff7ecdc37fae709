"""Exit statuses of the twin's programs, importing nothing but the standard library.

The ``vibsep`` command line and the ROS package's programs end with these, so that a script or
a supervisor tells a mistake it must fix from an interruption by the status alone. The signal
statuses are 128 + the signal number, what a shell reports for any program the signal killed.
"""

#: A bad argument, file or configuration, reported in one readable line (as argparse's own
#: usage errors): running again unchanged fails again, so a supervisor does not restart it.
EXIT_USAGE = 2
#: Stopped by Ctrl-C (128 + SIGINT) before the work was done.
EXIT_INTERRUPTED = 130
#: The reader of standard output went away (``vibsep simulate --json | head``): 128 + SIGPIPE,
#: so that a ``set -o pipefail`` script sees the same truncation from vibsep as from ``cat``.
EXIT_BROKEN_PIPE = 141
