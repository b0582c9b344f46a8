"""The ardupilot profile's model margin, measured on real flights
(dcdc.flights; tests/data/flights/README.md says where they come from)."""
from __future__ import annotations

import json
import math
import shutil
from pathlib import Path

import pytest

from dcdc import flights, profiles

DATA = Path(__file__).resolve().parent / "data" / "flights"
RECORD = DATA / "ardupilot.json"


def test_the_ardupilot_margin_is_the_one_its_real_flights_measure():
    margin, rows = flights.flights_margin(RECORD, profiles.profile("ardupilot", {"model_margin": 0}))
    assert len(rows) == len(json.loads(RECORD.read_text())["flights"]) >= 4
    shipped, source = profiles.MODEL_MARGINS["ardupilot"]
    # The profile's margin is the measured one, rounded up to a hundredth: not
    # below what a real flight exceeded, and not padded beyond it.
    assert shipped == math.ceil(margin * 100 - 1e-9) / 100
    assert "tests/data/flights" in source
    for r in rows:
        # The bound covers each real flight once the margin is applied.
        assert r["real_max_m"] <= r["bound_m"] * (1 + shipped) + 1e-12, r["flight"]
        assert r["bound_m"] == r["point_m"]  # nothing random on this profile: its one flight


def _record(tmp_path, **change):
    shutil.copy(DATA / "lap120.npz", tmp_path / "lap120.npz")
    flight = {"name": "one", "plan": "lap120.npz", "vehicles": 2,
              "homes_enu": [[0.0, 0.0, 0.0], [3.0, 0.0, 0.0]], "mission_options": {},
              "real_max_m": 0.3, "stopped": False}
    flight.update(change)
    path = tmp_path / "flights.json"
    path.write_text(json.dumps({"flights": [flight]}))
    return path


@pytest.mark.parametrize("change, words", [
    ({"real_max_m": "0.3"}, "flight one: real_max_m must be a number"),
    ({"real_max_m": -1.0}, "real_max_m must be above 0"),
    ({"vehicles": True}, "vehicles must be a whole number"),
    ({"stopped": 0}, "stopped must be true or false"),
    ({"homes_enu": [["a", 0.0, 0.0], [3.0, 0.0, 0.0]]}, "homes_enu must be 2 rows"),
    ({"homes_enu": [[0.0, 0.0, 0.0]]}, "homes_enu must be 2 rows"),
    ({"homes_enu": [[0.0, 0.0, 0.0], [1.0, float("nan"), 0.0]]}, "homes_enu must be 2 rows of finite"),
    ({"plan": "missing.npz"}, "plan 'missing.npz' not found"),
    ({"mission_options": {"warp": 9}}, "unknown keys ['warp']"),
])
def test_a_bad_flight_record_names_the_file_the_flight_and_the_key(tmp_path, change, words):
    path = _record(tmp_path, **change)
    with pytest.raises(flights.FlightRecordError) as error:
        flights.load_flights(path)
    assert str(path) in str(error.value) and words in str(error.value)


def test_a_record_file_that_is_not_one(tmp_path):
    path = tmp_path / "flights.json"
    path.write_text("{not json")
    with pytest.raises(flights.FlightRecordError, match="cannot read"):
        flights.load_flights(path)
    path.write_text(json.dumps({"flights": []}))
    with pytest.raises(flights.FlightRecordError, match="at least one flight"):
        flights.load_flights(path)


def test_the_px4_record_loads():  # (its prediction is 299 flights: bench/margin_bench.py --flights)
    loaded = flights.load_flights(DATA / "px4.json")
    assert [f["vehicles"] for f in loaded] == [4] and Path(loaded[0]["plan"]).is_file()


def test_a_record_loads_with_its_plan_made_absolute(tmp_path):
    loaded = flights.load_flights(_record(tmp_path))
    assert Path(loaded[0]["plan"]).is_absolute() and loaded[0]["homes_enu"].shape == (2, 3)
