"""Bounded waits of the node tests: spin a private executor until a condition holds."""

import time


def spin_until(executor, predicate, timeout, what='condition'):
    """Spin ``executor`` until ``predicate()`` is true; fail after ``timeout`` s naming ``what``."""
    deadline = time.monotonic() + timeout
    while not predicate():
        assert time.monotonic() < deadline, f'timed out after {timeout} s waiting for {what}'
        executor.spin_once(timeout_sec=0.01)
