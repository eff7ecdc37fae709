"""The scene tests' recordings: closed and checked by ``rerun rrd verify``, read back by entity."""

import subprocess

from rerun.chunk import RrdReader

from vibsep_ros.viz.scene import TIMELINE
from vibsep_ros.viz.sink import _rerun_executable


def close_and_verify(recording, path):
    """Flush and close ``recording`` (saved to ``path``); assert that the file verifies."""
    recording.flush()
    recording.disconnect()
    result = subprocess.run([_rerun_executable(), 'rrd', 'verify', str(path)],
                            capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stdout + result.stderr


def temporal_rows(path, entity, *columns):
    """``{time ns: (each column's value at that time)}`` of an entity's temporal rows, in time order."""
    rows = {}
    for chunk in RrdReader(path).stream():
        if chunk.entity_path == '/' + entity and not chunk.is_static:
            batch = chunk.to_record_batch()
            values = [batch.column(c).to_pylist() for c in columns]
            for index, t in enumerate(batch.column(TIMELINE).cast('int64').to_pylist()):
                rows[t] = tuple(v[index] for v in values)
    return dict(sorted(rows.items()))


def view_names(path):
    """Names of the views of each blueprint in the recording at ``path``, one set per blueprint."""
    reader = RrdReader(path)
    return [{name for chunk in reader.stream(store=store)
             if 'ViewBlueprint:display_name' in chunk.to_record_batch().schema.names
             for rows in chunk.to_record_batch().column('ViewBlueprint:display_name').to_pylist()
             for name in rows} for store in reader.blueprints()]
