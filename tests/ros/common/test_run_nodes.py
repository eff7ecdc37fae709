"""Several nodes of one process (``run_nodes``): a callback's exception, in the main thread or
in the nodes' own thread, ends the process non-zero after the other nodes were destroyed; what
start-up made is out of the garbage collector's walks."""

import os
import re
import subprocess
import sys
import textwrap

import pytest

SCRIPT = textwrap.dedent("""
    import gc
    import sys
    from rclpy.experimental import EventsExecutor
    from rclpy.node import Node
    from vibsep_ros.common.runtime import run_nodes

    class Failing(Node):
        def __init__(self, **kwargs):
            super().__init__('failing', **kwargs)
            self.create_timer(0.05, self.fail)

        def fail(self):
            print(f'collector: {len(gc.get_objects())} tracked, {gc.get_freeze_count()} frozen',
                  flush=True)
            raise RuntimeError('failing callback')

    class Recorder(Node):
        def __init__(self, **kwargs):
            super().__init__('recorder', **kwargs)
            self.ticks = 0
            self.create_timer(0.01, self.tick)

        def tick(self):
            self.ticks += 1

        def destroy_node(self):
            print('recorder destroyed', flush=True)
            super().destroy_node()

    own_thread = sys.argv[1:]
    sys.exit(run_nodes([(Recorder, {}, 'recorder'), (Failing, {}, 'failing')], (ValueError,),
                       args=[], executor_class=EventsExecutor, own_thread=own_thread))
""")


@pytest.mark.parametrize('own_thread', [[], ['failing'], ['recorder']])
def test_a_failing_callback_ends_the_process_after_the_others_are_destroyed(domain_id, own_thread):
    result = subprocess.run([sys.executable, '-c', SCRIPT, *own_thread],
                            env=dict(os.environ, ROS_DOMAIN_ID=str(domain_id)),
                            capture_output=True, text=True, timeout=60)
    assert result.returncode == 1, result.stdout + result.stderr
    assert 'recorder destroyed' in result.stdout, result.stdout + result.stderr
    assert 'RuntimeError: failing callback' in result.stderr, result.stderr
    # rclpy, numpy and the nodes: tens of thousands of objects a full collection no longer walks.
    tracked, frozen = map(int, re.search(r'collector: (\d+) tracked, (\d+) frozen', result.stdout).groups())
    assert frozen > 10_000 and frozen > 5 * tracked, result.stdout
