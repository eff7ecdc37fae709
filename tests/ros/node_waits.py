"""Bounded waits of the node tests: spin a private executor until a condition holds, or until
a service answers."""

import threading
import time


def spin_until(executor, predicate, timeout, what='condition'):
    """Spin ``executor`` until ``predicate()`` is true; fail after ``timeout`` s naming ``what``."""
    deadline = time.monotonic() + timeout
    while not predicate():
        assert time.monotonic() < deadline, f'timed out after {timeout} s waiting for {what}'
        executor.spin_once(timeout_sec=0.01)


def call_service(node, executor, service_type, name, request, timeout):
    """Call service ``name`` from ``node`` and return its answer: the service must appear within
    10 s, the answer within ``timeout`` s of spinning ``executor``."""
    client = node.create_client(service_type, name)
    assert client.wait_for_service(timeout_sec=10.0), f'no service {name}'
    future = client.call_async(request)
    spin_until(executor, future.done, timeout, what=f'answer of {name}')
    return future.result()


def in_new_thread(function, timeout):
    """``function()``'s result, called in a thread of its own (what it changes in its thread, such
    as its scheduling, never reaches the test's); its exception is raised here. Fails if it runs
    longer than ``timeout`` s, which its own waits must keep it within."""
    outcome = {}

    def work():
        try:
            outcome['result'] = function()
        except BaseException as error:  # handed to the test's thread below
            outcome['error'] = error

    worker = threading.Thread(target=work)
    worker.start()
    worker.join(timeout=timeout)
    assert not worker.is_alive(), f'still running after {timeout} s'
    if 'error' in outcome:
        raise outcome['error']
    return outcome['result']
