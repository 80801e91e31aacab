"""The shared checks of tshc.files.validate: the field named, the allowed range, the nearest key suggested."""

from __future__ import annotations

import json
import math

import pytest

from tshc.files.runfiles import json_safe, write_json
from tshc.files.validate import ValidationError, choice, did_you_mean, integer, keys, number, numbers


def test_unknown_key_names_the_nearest_allowed_one() -> None:
    with pytest.raises(
        ValidationError,
        match=r"^model\.params: unknown key\(s\) \['wheelbse'\] \(did you mean 'wheelbase' for",
    ):
        keys({"wheelbse": 3.0}, "model.params", ["wheelbase", "ts", "v_max"])
    assert did_you_mean(["colour"], ["model", "tasks"]) == ""  # nothing close: no guess
    with pytest.raises(ValidationError, match=r"missing key\(s\) \['goal'\]"):
        keys({"start": 1}, "tasks[0]", ["start", "goal"], required=["start", "goal"])


def test_ranges_are_named() -> None:
    assert integer(3, "tshc.n", 1) == 3
    with pytest.raises(ValidationError, match=r"^tshc\.n: 0 must be an integer >= 1$"):
        integer(0, "tshc.n", 1)
    with pytest.raises(ValidationError, match=r"must be an integer in \[1, 4\]"):
        integer(5, "x", 1, 4)
    with pytest.raises(ValidationError, match="must be an integer"):
        integer(True, "x", 0)  # a bool is not an integer here
    with pytest.raises(ValidationError, match=r"^sigma: 0.0 must be a finite number > 0.0$"):
        number(0.0, "sigma", lo=0.0, lo_open=True)
    with pytest.raises(ValidationError, match="must be a finite number"):
        number(math.inf, "x")
    assert number(math.inf, "x", finite=False) == math.inf
    assert numbers([1, 2.5], "scale", 2) == [1.0, 2.5]
    with pytest.raises(ValidationError, match=r"must be a list of 3 numbers"):
        numbers([1, 2], "scale", 3)
    with pytest.raises(ValidationError, match=r"'numbra' is not one of numba, ray \(did you mean 'numba' for 'numbra'"):
        choice("numbra", "run.backend", ["numba", "ray"])


def test_json_safe_writes_null_with_the_reason(tmp_path) -> None:
    doc = {"ret": -math.inf, "rows": [1.0, math.nan, {"p": math.inf}], "ok": 2.0}
    safe, why = json_safe(doc)
    assert safe == {"ret": None, "rows": [1.0, None, {"p": None}], "ok": 2.0}
    assert why == {"ret": "-inf", "rows[1]": "nan", "rows[2].p": "inf"}
    path = tmp_path / "s.json"
    write_json(path, doc)
    back = json.loads(path.read_text(), parse_constant=lambda c: pytest.fail(f"invalid JSON constant {c}"))
    assert back["ret"] is None and back["non_finite"]["ret"] == "-inf"
