"""The committed generated code is what a fresh derivation gives."""

from vibsep_core import derivation


def test_generated_module_is_current():
    source = derivation.generate_source([derivation.derive(variant) for variant in derivation.VARIANTS])
    assert source == derivation.GENERATED_PATH.read_text(encoding="utf-8"), (
        "run: python -m vibsep_core.derivation")
