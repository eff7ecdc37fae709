"""``twin.sh --params-file machine.yaml``: a real twin runs the machine file it was given.

A machine file (what ``vibsep calibrate --out`` writes) with a frame 20 % heavier than the
shipped one: the simulator's ``model.M`` is the file's, and the simulator, monitor and
diagnosis all name it as their ``params_file`` (the visualizer alike, checked without a twin in
``tests/ros/supervisor/test_machine_params_file.py``). One short twin, stopped as soon as
every node has answered.
"""

import pytest
import yaml
from rcl_interfaces.srv import GetParameters
from twin_harness import Probe, Twin

from vibsep_core.params import load_params, read_parameter_file
from vibsep_ros import interface

pytestmark = pytest.mark.twin  # starts a whole twin (twin.sh)

NS = '/calibrated'
HEAVIER = 1.2


def get_parameter(probe, node, name):
    # The monitor and diagnosis start once the first pose is out: wait for them as for a start.
    response = probe.call(GetParameters, f'{node}/get_parameters', GetParameters.Request(names=[name]),
                          timeout=30.0)
    return response.values[0]


def test_every_modelling_node_runs_the_machine_file(domain_id, tmp_path):
    document = read_parameter_file(None)
    document['M'] = HEAVIER * document['M']
    machine = tmp_path / 'machine.yaml'
    machine.write_text(yaml.safe_dump(document), encoding='utf-8')
    twin = Twin(tmp_path / 'twin.log', '--params-file', str(machine), '--namespace', NS, '--duration', '40',
                domain_id=domain_id)
    probe = Probe(domain_id, NS)
    try:
        probe.wait_for_twin()
        assert get_parameter(probe, interface.SIMULATOR_NODE, 'model.M').double_value == pytest.approx(
            HEAVIER * load_params(None).M, rel=1e-12)
        for node in (interface.SIMULATOR_NODE, interface.MONITOR_NODE, interface.DIAGNOSIS_NODE):
            assert get_parameter(probe, node, 'params_file').string_value == str(machine), node
        assert twin.stop() == 0
    finally:
        probe.close()
        twin.kill()
