"""The builder: the parts close in order even when one fails; a board without its bus fails naming it."""

from __future__ import annotations

import pytest

from hilnav import config as hconfig
from hilnav.service.board import Board
from hilnav.service.builder import Parts, build
from hilnav.service.devices import StartupError
from hilnav.service.fusion import EstimatorSlot
from hilnav.service.runtime import VirtualRuntime
from sim.clock import VirtualClock
from tests.service.fakes import FakeSource


class Failing(FakeSource):
    def close(self) -> None:
        raise OSError("EIO")


def test_parts_close_everything_even_when_one_fails(caplog: pytest.LogCaptureFixture) -> None:
    first, last = FakeSource(), FakeSource()
    parts = Parts(platform=last, hil=Failing(), i2c=first)  # type: ignore[arg-type]
    parts.close()
    assert first.closed and last.closed  # the platform last, after a part that failed to close
    assert any("closing Failing failed" in r.getMessage() for r in caplog.records)


def test_a_board_without_its_bus_fails_naming_it_and_leaves_nothing_open() -> None:
    cfg = hconfig.from_dict({"devices": {"i2c_bus": 250}}, "test")
    parts = Parts(platform=Board(cfg))  # the board's constructor does no I/O
    clock = VirtualClock()
    with pytest.raises(StartupError, match="/dev/i2c-250"):
        build(parts, cfg, EstimatorSlot(cfg.nav), VirtualRuntime(clock, 0.01), None, monotonic=clock.now)
    assert parts.component is None  # the devices first: no link was opened for a service that cannot run
    parts.close()


def test_the_service_is_built_in_order_with_its_sinks_and_parameters_on_the_running_estimator(tmp_path) -> None:
    """Everything the fusion step feeds is passed at construction: the recorder, the MAVLink component and
    (with --sim) the rig's receiver pace, in that order; the parameters act on the estimator that runs."""
    from hilnav.daemon import Service
    from hilnav.telemetry.params import PARAM_TYPE_REAL32, ParamStore

    cfg = hconfig.from_dict({"record": {"dir": str(tmp_path)}, "mavlink": {"outputs": ["udpout:127.0.0.1:9"]}},
                            "test")
    svc = Service(cfg, sim=True)
    svc.open_virtual(VirtualClock())
    try:
        assert [s.name for s in svc.fusion.sinks] == ["recorder", "mavlink", "sim-gps"]
        assert svc.fusion.slot is svc.slot and svc.fusion.clock is svc.rig.clock
        svc.advance_virtual(1.0)
        store = ParamStore(svc.params())
        gate = svc.estimator.cfg.baro_gate_m
        outcome = store.set("NAV_BARO_GATE", gate + 1.0, PARAM_TYPE_REAL32)  # a ground station's PARAM_SET
        assert outcome.refused == "" and svc.fusion.estimator.cfg.baro_gate_m == gate + 1.0  # the running one
    finally:
        svc.close_virtual()
