"""The supervisor's restart policy (vibsep_ros.supervisor.respawn): backoff, cap, reset, settings file."""

import pytest

from vibsep_ros.supervisor.respawn import Backoff, RespawnSettings, settings_from_params_file

SETTINGS = RespawnSettings(enabled=True, initial_delay=0.5, max_delay=4.0, stable_period=60.0)


def test_delay_doubles_per_quick_death_up_to_the_cap():
    backoff = Backoff(SETTINGS)
    now, delays = 0.0, []
    backoff.started(now)
    for _ in range(6):
        now += 1.0  # dies a second after each start
        delays.append(backoff.died(now))
        now += delays[-1]
        backoff.started(now)
    assert delays == [0.5, 1.0, 2.0, 4.0, 4.0, 4.0]
    assert backoff.restarts == 6


@pytest.mark.parametrize('ran, delay', [(59.9, 1.0), (60.0, 0.5), (3600.0, 0.5)])
def test_a_stable_run_resets_the_backoff(ran, delay):
    backoff = Backoff(SETTINGS)
    backoff.started(0.0)
    assert backoff.died(1.0) == 0.5
    backoff.started(1.5)
    assert backoff.died(1.5 + ran) == delay


def test_settings_from_the_supervisor_section(tmp_path):
    path = tmp_path / 'twin.yaml'
    path.write_text('/**/simulator:\n  ros__parameters:\n    respawn: 3\n'
                    '/**/supervisor:\n  ros__parameters:\n    respawn: true\n'
                    '    respawn_max_delay: 8.0\n')
    assert settings_from_params_file(path) == RespawnSettings(enabled=True, max_delay=8.0)


@pytest.mark.parametrize('text, message', [
    ('supervisor:\n  ros__parameters:\n    respawn: "yes"\n', 'respawn: must be true or false'),
    ('supervisor:\n  ros__parameters:\n    respawn_max_delay: -1\n',
     r'respawn_max_delay: must be a number in \[0, 3600\] s'),
    ('supervisor:\n  ros__parameters:\n    respawn_max_delay: .nan\n', 'respawn_max_delay'),
    ('supervisor:\n  ros__parameters:\n    respawn_initial_delay: 9.0\n    respawn_max_delay: 1.0\n',
     'respawn_max_delay: must be >= respawn_initial_delay 9 s'),
    ('supervisor:\n  ros__parameters:\n    respawn_delay: 1.0\n',
     'unknown supervisor parameter respawn_delay'),
    ('supervisor: [\n', 'not a YAML parameter file'),
])
def test_bad_settings_name_the_key(tmp_path, text, message):
    path = tmp_path / 'bad.yaml'
    path.write_text(text)
    with pytest.raises(ValueError, match=message):
        settings_from_params_file(path)
