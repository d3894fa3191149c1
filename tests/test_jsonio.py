"""The one strict-JSON writer of results files (:mod:`falcon_twin.jsonio`)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from strict_json import load

from falcon_twin.experiments import results
from falcon_twin.jsonio import to_jsonable, write_json


def test_write_json_is_strict_and_maps_non_finite_to_null(tmp_path):
    data = {"nan": math.nan, "inf": np.float64(np.inf), "arr": np.array([1.0, np.nan]),
            "n": np.int64(3), 4: (1, 2)}
    path = write_json(tmp_path / "m.json", data)
    assert load(path) == {"nan": None, "inf": None, "arr": [1.0, None], "n": 3, "4": [1, 2]}
    assert path.read_text().endswith("\n")
    (tmp_path / "bad.json").write_text(json.dumps({"x": math.nan}))  # Python's default
    with pytest.raises(ValueError, match="non-standard"):  # the reader is strict
        load(tmp_path / "bad.json")
    with pytest.raises(TypeError):  # no silent str() of what JSON has no type for
        write_json(tmp_path / "o.json", {"x": object()})
    # the experiments' results folders use the same writer
    assert results.write_json is write_json and results.to_jsonable is to_jsonable
