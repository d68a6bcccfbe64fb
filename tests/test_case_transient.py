"""[transient] case keys: strict validation, one-line errors naming file, key and value."""

import os

import pytest

from shearband import load_case
from shearband.errors import CaseFileError

CASES = os.path.join(os.path.dirname(__file__), os.pardir, "cases")


@pytest.fixture
def case():
    return load_case(os.path.join(CASES, "transient_3d.toml"))


def test_the_committed_scene(case):
    settings = case.transient
    assert settings.relaxation_time == 10.0
    assert settings.snapshots[0] == 0.0 and settings.snapshots[-1] == settings.t_end
    assert len(settings.snapshots) == 21
    assert case.model.density.name == "coupled"


def test_explicit_snapshots(case):
    data = {k: dict(v) for k, v in case.data.items()}
    del data["transient"]["n_snapshots"]
    data["transient"]["snapshots"] = [0, 1.5, 200]
    from shearband import parse_case

    assert parse_case(data, source="x", base_dir=None).transient.snapshots == (0.0, 1.5, 200.0)


@pytest.mark.parametrize(("values", "key", "text"), [
    ({"transient.relax_time": 1.0}, "transient.relax_time", "did you mean 'relaxation_time'?"),
    ({"transient.t_end": -1.0}, "transient.t_end", "-1.0: expected a time > 0 (tau0)"),
    ({"transient.relaxation_time": "10"}, "transient.relaxation_time", "'10': expected a time"),
    ({"transient.cells": 4}, "transient.cells", "4: expected an integer >= 8"),
    ({"transient.n_snapshots": 1}, "transient.n_snapshots", "1: expected an integer >= 2"),
    ({"transient.snapshots": [0.0]}, "transient.snapshots", "not both"),
])
def test_bad_values_name_file_key_and_value(case, values, key, text):
    with pytest.raises(CaseFileError) as info:
        case.with_values(values)
    message = str(info.value)
    assert info.value.key == key
    assert message.startswith(f"{case.source}: {key}: ")
    assert text in message
    assert "\n" not in message


def test_snapshots_must_increase_within_t_end(case):
    data = {k: dict(v) for k, v in case.data.items()}
    del data["transient"]["n_snapshots"]
    from shearband import parse_case

    for bad in ([0.0, 5.0, 3.0], [0.0, 300.0], [], "0,1"):
        data["transient"]["snapshots"] = bad
        with pytest.raises(CaseFileError, match=r"snapshots: .*expected a non-empty list"):
            parse_case(data, source="x", base_dir=None)


def test_missing_keys_and_density(case):
    with pytest.raises(CaseFileError, match=r"transient\.t_end: missing"):
        data = {k: dict(v) for k, v in case.data.items()}
        del data["transient"]["t_end"]
        from shearband import parse_case

        parse_case(data, source="x", base_dir=None)
    prescribed = load_case(os.path.join(CASES, "dilatancy_exponential_3d.toml"))
    with pytest.raises(CaseFileError, match="needs \\[density\\] profile = 'coupled'"):
        prescribed.with_values({"transient.relaxation_time": 1.0, "transient.t_end": 5.0})
