"""Scenario files: exact round trip, packaged examples, clear errors."""

from __future__ import annotations

import json

import numpy as np
import pytest

from pin_env.errors import ValidationError
from pin_env.scenarios import Scenario, load_scenario, packaged_scenarios, save_scenario, scenario_from_dict


def test_packaged_scenarios_load_by_name():
    assert set(packaged_scenarios()) >= {"paper-system-1", "paper-system-2", "paper-threshold-example"}
    sc = load_scenario("paper-threshold-example")
    assert sc.period == 1.0 and sc.gains == (5.0,)
    np.testing.assert_array_equal(sc.system.coupling, [[1.6, -1.0], [-0.6, 0.8]])


@pytest.mark.parametrize("name", ["paper-system-1", "paper-system-2", "paper-threshold-example"])
def test_round_trip_is_exact(name, tmp_path):
    sc = load_scenario(name)
    path = tmp_path / "s.json"
    save_scenario(sc, path)
    again = load_scenario(path)
    assert again == sc
    save_scenario(again, tmp_path / "t.json")
    assert (tmp_path / "t.json").read_text() == path.read_text()


def test_round_trip_of_laplacians_and_awkward_floats(tmp_path):
    rng = np.random.default_rng(1)
    adj = rng.uniform(0, 1, (2, 4, 4)) * (rng.random((2, 4, 4)) < 0.7)
    adj[:, range(4), range(4)] = 0
    laps = [np.diag(a.sum(1)) - a for a in adj]
    data = {
        "name": "x",
        "A": (rng.normal(size=(2, 2)) / 3).tolist(),
        "coupling": [[0.1, 0.2], [0.3, 1 / 3]],
        "r": 0.1 + 0.2,
        "laplacians": [m.tolist() for m in laps],
        "dwell": [1 / 3, 2 / 3],
        "period": 1e-7,
        "gains": [0.0, 1 / 7],
    }
    sc = scenario_from_dict(data, check_assumption=False)
    assert sc.topology_format == "laplacians"
    save_scenario(sc, tmp_path / "s.json")
    assert load_scenario(tmp_path / "s.json", check_assumption=False) == sc
    assert "laplacians" in json.loads((tmp_path / "s.json").read_text())


def base():
    return json.loads(json.dumps(load_scenario("paper-system-1").to_dict()))


@pytest.mark.parametrize(
    "mutate, pattern",
    [
        (lambda d: d.pop("A"), r"A: got nothing \(missing\)"),
        (lambda d: d.update(laplacians=[]), "exactly one of"),
        (lambda d: d.pop("adjacency"), "exactly one of"),
        (lambda d: d.update(colour="red"), "unknown field"),
        (lambda d: d.update(r=0), "r: got 0"),
        (lambda d: d.update(period=-2), "period"),
        (lambda d: d.update(gains=[]), "gains"),
        (lambda d: d.update(gains=[-1.0]), "gains"),
        (lambda d: d.update(dwell=[0.5, 0.5]), "dwell"),
        (lambda d: d.update(name=3), "name"),
        (lambda d: d["adjacency"][1][0].__setitem__(0, 1), r"adjacency\[1\]\[0\]\[0\]"),
        (lambda d: d.update(A="abc"), "A"),
    ],
)
def test_bad_scenarios_name_the_field(mutate, pattern):
    data = base()
    mutate(data)
    with pytest.raises(ValidationError, match=pattern):
        scenario_from_dict(data)


def test_bad_files(tmp_path):
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    with pytest.raises(ValidationError, match="invalid JSON"):
        load_scenario(bad)
    with pytest.raises(ValidationError, match="packaged name"):
        load_scenario(tmp_path / "missing.json")
    bad.write_text("[1, 2]")
    with pytest.raises(ValidationError, match="JSON object"):
        load_scenario(bad)


def test_require_period():
    sc = Scenario(load_scenario("paper-system-1").system)
    with pytest.raises(ValidationError, match="period"):
        sc.require_period()
    assert sc.require_period(2) == 2.0
