"""Garbage parameter files and ``--set`` values: a ParameterError naming the field, or through
the CLI one line and exit 2 -- never another exception, a traceback or a hang.

Property-based (hypothesis), derandomized so that every run tries the same examples.
"""

import math

import pytest
import yaml
from hypothesis import HealthCheck, given, settings, strategies as st

from vibsep_core import cli, params
from vibsep_core.params import PARAM_KEYS, ParameterError, load_params

GARBAGE = settings(max_examples=60, derandomize=True, deadline=None, database=None,
                   suppress_health_check=[HealthCheck.function_scoped_fixture,
                                          HealthCheck.too_slow])

DEFAULT = yaml.safe_load(params.DEFAULT_PARAMS_PATH.read_text(encoding="utf-8"))

numbers = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),  # NaN, +-inf, subnormals, +-1.8e308
    st.integers(min_value=-(10 ** 400), max_value=10 ** 400),  # beyond any float too
    st.sampled_from([0, -0.0, 5e-324, 1e-300, 1e300, -1e300]))
scalars = st.one_of(numbers, st.booleans(), st.none(), st.text(max_size=20),
                    st.binary(max_size=8), st.dates())
values = st.recursive(scalars, lambda inner: st.one_of(
    st.lists(inner, max_size=5), st.dictionaries(st.text(max_size=8), inner, max_size=4)),
    max_leaves=12)
keys = st.one_of(st.sampled_from(PARAM_KEYS), st.text(max_size=12),
                 st.integers(), st.booleans(), st.none())


@st.composite
def documents(draw):
    """The shipped mapping with a few keys replaced, removed or added, or any YAML value."""
    if draw(st.booleans()):
        return draw(values)
    document = dict(DEFAULT)
    for _ in range(draw(st.integers(1, 3))):
        action = draw(st.sampled_from(["replace", "remove", "add"]))
        if action == "replace":
            document[draw(st.sampled_from(PARAM_KEYS))] = draw(values)
        elif action == "remove":
            document.pop(draw(st.sampled_from(PARAM_KEYS)), None)
        else:
            document[draw(keys)] = draw(values)
    return document


def _loads_or_names_the_field(path):
    """load_params either succeeds or raises ParameterError with a one-line message."""
    try:
        load_params(path)
    except ParameterError as error:
        message = str(error)
        assert len(message.splitlines()) == 1
        assert message.startswith((f"{error.field}: ", f"{error.field!r}: ")), message
        return error
    return None


@GARBAGE
@given(document=documents())
def test_random_yaml_is_loaded_or_refused_naming_the_field(tmp_path, document):
    path = tmp_path / "params.yaml"
    try:
        text = yaml.safe_dump(document, allow_unicode=True)
    except yaml.representer.RepresenterError:
        return  # not representable in YAML (e.g. a date as key): nothing to write
    path.write_text(text, encoding="utf-8")
    _loads_or_names_the_field(path)


@GARBAGE
@given(text=st.text(max_size=300))
def test_random_text_is_loaded_or_refused_naming_the_file(tmp_path, text):
    path = tmp_path / "params.yaml"
    path.write_text(text, encoding="utf-8", errors="surrogatepass")
    error = _loads_or_names_the_field(path)
    assert error is not None  # random text never holds all the parameters


@GARBAGE
@given(data=st.binary(max_size=300))
def test_random_bytes_are_refused_as_a_file(tmp_path, data):
    path = tmp_path / "params.yaml"
    path.write_bytes(data)
    assert _loads_or_names_the_field(path) is not None


@GARBAGE
@given(key=st.sampled_from(PARAM_KEYS), first=numbers, second=numbers)
def test_a_key_given_twice_is_refused_with_its_line(tmp_path, key, first, second):
    text = params.DEFAULT_PARAMS_PATH.read_text(encoding="utf-8")
    text += f"\n{key}: {yaml.safe_dump(first).splitlines()[0]}\n"
    text += f"{key}: {yaml.safe_dump(second).splitlines()[0]}\n"
    path = tmp_path / "params.yaml"
    path.write_text(text, encoding="utf-8")
    with pytest.raises(ParameterError, match=rf"^file: .* key '{key}' given twice \(line \d+\)"):
        load_params(path)


@pytest.mark.parametrize("text, message", [
    ("", "must be a mapping"),
    ("[" * 20_000 + "]" * 20_000, "is not valid YAML"),
    ("\x00" * 64, "is not valid YAML"),
    (yaml.safe_dump({**DEFAULT, "ÿ_d": 1}, allow_unicode=True), "^ÿ_d: unknown parameter"),
])
def test_edge_files_are_refused(tmp_path, text, message):
    path = tmp_path / "params.yaml"
    path.write_text(text, encoding="utf-8")
    with pytest.raises(ParameterError, match=message):
        load_params(path)


def test_a_100_mb_file_is_refused_before_it_is_parsed(tmp_path):
    path = tmp_path / "huge.yaml"
    with path.open("wb") as stream:
        stream.write(b"# " + b"x" * (100 * 2 ** 20) + b"\n")
    with pytest.raises(ParameterError, match=r"^file: .* is 104\.9 MB; a parameter file is at most"):
        load_params(path)


def test_an_integer_beyond_float_is_out_of_range():
    with pytest.raises(ParameterError, match=r"^k_x: must be a finite number|^k_x: must be"):
        load_params(overrides={"k_x": 10 ** 400})


set_texts = st.one_of(
    st.text(max_size=30),
    st.builds(lambda k, v: f"{k}={v}", st.sampled_from(PARAM_KEYS), st.text(max_size=20)),
    st.builds(lambda k, v: f"{k}={v!r}", st.sampled_from(PARAM_KEYS),
              numbers.filter(lambda x: not isinstance(x, int) or abs(x) < 10 ** 30)),
    st.builds(lambda k, v: f"{k}={','.join(map(repr, v))}", st.sampled_from(PARAM_KEYS),
              st.lists(st.floats(), max_size=5)))


@GARBAGE
@given(text=set_texts)
def test_set_values_run_or_end_with_one_line_and_exit_2(capsys, text):
    # ``modes`` is the cheapest subcommand that builds the model from the parameters.
    status = cli.main(["modes", f"--set={text}"])
    captured = capsys.readouterr()
    assert status in (0, 2), captured.err
    if status == 2:
        lines = captured.err.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("vibsep: error: "), captured.err
        assert "Traceback" not in captured.err
    else:
        key, _, raw = text.partition("=")
        assert key.strip() in PARAM_KEYS and all(
            math.isfinite(float(part)) for part in raw.split(","))
