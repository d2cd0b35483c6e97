"""hilnav.telemetry.params: the parameter protocol's store (ids, lookups, refusals that name the reason, the
float32 echo) and the estimator's parameters over a NavConfig."""

from __future__ import annotations

import math
from dataclasses import replace
from typing import Any

import numpy as np
import pytest

from hilnav.nav.config import NavConfig
from hilnav.telemetry.encode import PARAM_TYPE_REAL32
from hilnav.telemetry.params import NAV_PARAMS, Param, ParamStore, nav_params


def held(value: float = 1.0, lo: float = 0.0, hi: float = 10.0,
         refuse_above: float = math.inf) -> tuple[Param, list[float]]:
    box = [value]

    def set_(v: float) -> None:
        if v > refuse_above:
            raise ValueError(f"{v} would be unstable")
        box[0] = v

    return Param("X_GAIN", lambda: box[0], set_, "a gain", lo, hi), box


def test_ids_are_checked_and_unique() -> None:
    p, _ = held()
    with pytest.raises(ValueError, match=r"'1BAD' is not 1\.\.16 letters"):
        ParamStore([replace(p, name="1BAD")])
    with pytest.raises(ValueError, match="'XXXXXXXXXXXXXXXXX' is not"):  # 17 characters
        ParamStore([replace(p, name="X"), replace(p, name="X" * 17)])
    with pytest.raises(ValueError, match="declared twice"):
        ParamStore([p, p])


def test_reads_by_index_and_by_id() -> None:
    a, _ = held()
    b = replace(a, name="Y_GAIN")
    s = ParamStore([a, b])
    assert (s.count, s.names) == (2, ["X_GAIN", "Y_GAIN"])
    assert s.request_read("", 1) == 1 and s.request_read("", 2) is None
    assert s.request_read("Y_GAIN", -1) == 1 and s.request_read("NOPE", -1) is None
    assert s.request_read("X_GAIN", -2) is None


def test_a_set_applies_or_says_why_not() -> None:
    p, box = held(refuse_above=5.0)
    s = ParamStore([p])
    assert s.set("X_GAIN", 2.5, PARAM_TYPE_REAL32).refused == "" and box == [2.5]
    assert s.set("NOPE", 1.0, PARAM_TYPE_REAL32).index is None
    assert "only MAV_PARAM_TYPE_REAL32" in s.set("X_GAIN", 1.0, 6).refused
    assert "not a finite number" in s.set("X_GAIN", math.nan, PARAM_TYPE_REAL32).refused
    assert s.set("X_GAIN", 11.0, PARAM_TYPE_REAL32).refused == "X_GAIN = 11.0 is outside its range 0..10"
    assert s.set("X_GAIN", 6.0, PARAM_TYPE_REAL32).refused == "6.0 would be unstable"
    assert box == [2.5]  # nothing refused was applied


def test_a_broken_getter_or_setter_never_raises_into_the_loop() -> None:
    def boom(*_: Any) -> float:
        raise RuntimeError("bug")

    s = ParamStore([Param("BROKEN", boom, boom)])
    assert math.isnan(s.value(0))
    assert s.set("BROKEN", 1.0, PARAM_TYPE_REAL32).refused == "setter failed: RuntimeError: bug"


def test_the_value_goes_out_as_float32() -> None:
    p, _ = held(value=0.1)
    assert ParamStore([p]).value(0) == float(np.float32(0.1)) != 0.1


def test_the_estimators_parameters_read_and_set_its_config() -> None:
    cfg = [NavConfig()]

    def reconfigure(**changes: Any) -> None:
        cfg[0] = cfg[0].with_(**changes)  # NavConfig refuses an unstable or invalid set with ValueError

    s = ParamStore(nav_params(lambda: cfg[0], reconfigure))
    assert s.names == [*(pid for pid, *_ in NAV_PARAMS), "NAV_MODE"]
    i = s.lookup("NAV_DMAX")
    assert i is not None and s.value(i) == float(np.float32(cfg[0].dmax_m))
    assert s.set("NAV_DMAX", 7.0, PARAM_TYPE_REAL32).refused == "" and cfg[0].dmax_m == 7.0
    assert s.set("NAV_MODE", 1.0, PARAM_TYPE_REAL32).refused == "" and cfg[0].mode == "tanh"
    assert "NAV_MODE must be" in s.set("NAV_MODE", 1.5, PARAM_TYPE_REAL32).refused
    assert s.value(s.lookup("NAV_MODE") or 0) == 1.0
