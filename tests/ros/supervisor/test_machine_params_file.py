"""``twin.sh --params-file machine.yaml``: a machine file (what ``vibsep calibrate --out``
writes) is given to every node that models the machine; a ROS parameter file goes through as
before; a bad machine file stops ``twin.sh`` with one line (exit 2)."""

from pathlib import Path

import pytest
import yaml
from ament_index_python.packages import get_package_prefix, get_package_share_directory

from vibsep_core.exit_codes import EXIT_USAGE
from vibsep_core.params import load_params, read_parameter_file
from vibsep_ros.supervisor import main as supervisor

EXECUTABLES = Path(get_package_prefix('vibsep_ros')) / 'lib' / 'vibsep_ros'
PACKAGE_FILE = str(Path(get_package_share_directory('vibsep_ros')) / 'config' / 'twin.yaml')
#: The nodes that take a params_file parameter (their ParameterSpec) and so the machine.
MODELLING = {'simulator', 'monitor', 'diagnosis', 'visualizer'}


def commands(*argv):
    return supervisor.node_commands(supervisor.parse_args(list(argv)), EXECUTABLES, Path('/out'))


def _option(argv, flag):
    """Every value following ``flag`` in ``argv``."""
    return [argv[i + 1] for i, token in enumerate(argv) if token == flag]


@pytest.fixture
def machine(tmp_path):
    """A calibrated machine: the shipped parameters with a heavier frame, and a spec section."""
    document = read_parameter_file(None)
    document['M'] = 1.2 * document['M']
    document['spec'] = {'stroke_mm': [2.0, 3.0]}
    path = tmp_path / 'machine.yaml'
    path.write_text(yaml.safe_dump(document), encoding='utf-8')
    return path


def test_a_machine_file_reaches_every_node_that_models_the_machine(machine):
    nodes = commands('--params-file', str(machine), '--process-per-node')
    names = {identity.kind for identity, _ in nodes}
    assert MODELLING <= names
    for identity, argv in nodes:
        parameters = _option(argv, '-p')
        given = [p.split(':=', 1)[1] for p in parameters if p.startswith('params_file:=')]
        assert given == ([str(machine)] if identity.kind in MODELLING else []), identity.kind
        # The ROS parameters are the package's own.
        assert _option(argv, '--params-file') == [PACKAGE_FILE]
    # What the nodes will load is the calibrated machine (independent: the file's own value).
    assert load_params(given_path(nodes)).M == pytest.approx(1.2 * load_params(None).M, rel=1e-12)


def given_path(nodes):
    argv = dict((identity.kind, argv) for identity, argv in nodes)['simulator']
    return next(p.split(':=', 1)[1] for p in _option(argv, '-p') if p.startswith('params_file:='))


def test_a_relative_machine_file_is_given_as_an_absolute_path(machine, monkeypatch):
    monkeypatch.chdir(machine.parent)
    assert given_path(commands('--params-file', machine.name, '--process-per-node')) == str(machine.resolve())


@pytest.mark.parametrize('layout, modelling', [
    (['--shared'], ('visualizer', 'monitor', 'diagnosis')),
    ([], ('visualizer', 'simulator', 'monitor', 'diagnosis')),
], ids=['shared', 'default'])
def test_hosts_hand_the_machine_file_to_each_hosted_node(machine, layout, modelling):
    nodes = dict((identity.kind, argv) for identity, argv in commands('--params-file', str(machine), *layout))
    host = nodes['host']
    hosted = ' '.join(host).split(' --node ')[1:]
    by_name = {chunk.split(' ', 1)[0]: chunk for chunk in hosted}
    assert {*modelling, 'logger'} <= set(by_name)
    for name in modelling:
        assert f'params_file:={machine}' in by_name[name], name
    assert 'params_file:=' not in by_name['logger']


def test_a_ros_parameter_file_goes_through_unchanged(tmp_path):
    ros_file = tmp_path / 'twin.yaml'
    ros_file.write_text('/**/simulator:\n  ros__parameters:\n    real_time_factor: 2.0\n', encoding='utf-8')
    for _, argv in commands('--params-file', str(ros_file), '--process-per-node'):
        assert _option(argv, '--params-file') == [str(ros_file)]
        assert not any(p.startswith('params_file:=') for p in _option(argv, '-p'))


def _shipped_with(changes):
    document = read_parameter_file(None)
    document.update(changes)
    return yaml.safe_dump(document)


@pytest.mark.parametrize('content, words', [
    (_shipped_with({'k_x': -5.0}), 'k_x: '),
    (_shipped_with({'kx': 1.0}), "kx: unknown parameter; did you mean 'k_x'"),
    ('k_x: 1.0\n', 'missing'),
    ('M: [1, 2\n', 'not valid YAML'),
    ('- 1\n- 2\n', 'mapping'),
])
def test_a_bad_machine_file_is_one_line_and_exit_2(tmp_path, capsys, content, words):
    path = tmp_path / 'machine.yaml'
    path.write_text(content, encoding='utf-8')
    with pytest.raises(SystemExit) as stop:
        supervisor.parse_args(['--params-file', str(path)])
    assert stop.value.code == EXIT_USAGE
    error = capsys.readouterr().err
    assert error.count('\n') == 1 and error.startswith('twin.sh: --params-file: ') and words in error, error


def test_a_missing_file_is_one_line_and_exit_2(tmp_path, capsys):
    with pytest.raises(SystemExit) as stop:
        supervisor.parse_args(['--params-file', str(tmp_path / 'nowhere.yaml')])
    assert stop.value.code == EXIT_USAGE
    error = capsys.readouterr().err
    assert error.count('\n') == 1 and 'nowhere.yaml' in error, error
