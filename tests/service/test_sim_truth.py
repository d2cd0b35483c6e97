"""``--sim-truth``: the simulated chips follow an external simulator's vehicle (SIM_STATE), through the real
drivers and the estimator, on the virtual runtime; a simulator stand-in replaces the link (simtruth.TruthLink)."""

from __future__ import annotations

import math
from typing import Any, ClassVar

import numpy as np
import pytest

from hilnav import config as hconfig
from hilnav.cmd.run import add_arguments, build_config
from hilnav.configload import ConfigError
from hilnav.daemon import Service
from hilnav.service import simrig
from hilnav.service.devices import StartupError
from hilnav.telemetry.mav import mavlink
from sim.clock import VirtualClock

G = 9.80665
GROUND_S, ARM_S = 20.0, 15.0
GAP = (45.0, 1.0)  # the simulator goes quiet for 1 s


def vehicle(t: float) -> tuple[float, float, float]:
    """A copter's climb of 20 m: (alt m, v_up m/s, a_up m/s²); 1 m/s² for 2 s, 2 m/s for 8 s, -1 m/s² for 2 s."""
    x = t - GROUND_S
    if x <= 0:
        return 500.0, 0.0, 0.0
    if x <= 2:
        return 500.0 + x * x / 2, x, 1.0
    if x <= 10:
        return 502.0 + 2 * (x - 2), 2.0, 0.0
    if x <= 12:
        y = x - 10
        return 518.0 + 2 * y - y * y / 2, 2.0 - y, -1.0
    return 520.0, 0.0, 0.0


def sim_state(t: float) -> Any:
    alt, v_up, a_up = vehicle(t)
    return mavlink.MAVLink_sim_state_message(
        1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, -(G + a_up), 0.0, 0.0, 0.0, 44.8, 20.45, alt, 0.0, 0.0,
        0.0, 0.0, -v_up, round(44.8e7), round(20.45e7))


class FakeSimulator:
    """What simtruth.TruthLink gives the rig, fed by a scripted vehicle at 100 Hz of the rig's clock."""

    instances: ClassVar[list[FakeSimulator]] = []

    def __init__(self, url: str, rate_hz: float, on_truth: Any, *, now: Any, system_id: int,
                 component_id: int) -> None:
        self.on_truth, self.now = on_truth, now
        self.counters = {"truth_messages": 0}
        self.armed = False
        self.next_t = 0.0
        self.shared: Any = None
        self.pending_reads = 0
        self.unread: tuple[float, float] | None = None  # the loop does not get to read in this span
        FakeSimulator.instances.append(self)

    def wait_first(self, wait_s: float, have_truth: Any) -> bool:
        self.feed()
        return bool(have_truth())

    def share(self, component: Any) -> bool:
        self.shared = component
        return True

    def attach(self, sched: Any) -> None:
        sched.every("fake-simulator", 0.01, self._on_loop)

    def _on_loop(self) -> None:
        if self.unread is None or not self.unread[0] <= self.now() < self.unread[1]:
            self.feed()

    def feed(self) -> None:
        now = self.now()
        while self.next_t <= now + 1e-9:
            t, self.next_t = self.next_t, self.next_t + 0.01
            if GAP[0] <= t < GAP[0] + GAP[1]:
                continue
            self.armed = t >= ARM_S
            self.counters["truth_messages"] += 1
            self.on_truth(sim_state(t), t)

    def read_pending(self, now_s: float) -> None:
        self.pending_reads += 1
        self.feed()  # what a busy loop left in the socket

    def close(self) -> None:
        pass


@pytest.fixture
def fake_simulator(monkeypatch: pytest.MonkeyPatch) -> type[FakeSimulator]:
    FakeSimulator.instances = []
    monkeypatch.setattr(simrig, "TruthLink", FakeSimulator)
    return FakeSimulator


def truth_cfg(port: int = 14999) -> hconfig.HilnavConfig:
    url = f"udpin:127.0.0.1:{port}"
    return hconfig.from_dict({"mavlink": {"outputs": [url], "profile": "ardupilot"}, "sim": {"truth": {"url": url}}})


def test_the_chips_follow_the_external_vehicle_through_drivers_and_estimator(fake_simulator: Any) -> None:
    svc = Service(truth_cfg(), sim=True)
    svc.open_virtual(VirtualClock())
    errs: list[float] = []
    try:
        rig = svc.rig
        assert rig.live is not None and fake_simulator.instances[0].shared is svc.component  # the output link
        svc.advance_virtual(GROUND_S - 1.0)
        # on the ground with the motors stopped, then armed: still enough for a static alignment
        assert svc.estimator.aligned_by == "static"
        while svc.clock.now() < GAP[0] - 0.5:
            svc.advance_virtual(0.25)
            sol = svc.estimator.solution()
            errs.append(sol.alt_m - vehicle(svc.clock.now() - rig.live.latency_s)[0])
        assert svc.estimator.solution().alt_m == pytest.approx(520.0, abs=1.0)  # it climbed with the vehicle
        svc.advance_virtual(GAP[1] + 0.5)  # the simulator goes quiet: the chips leave the bus
        gate_entered = dict(svc.fusion.gate.counts)
        svc.advance_virtual(15.0)
        counters = svc.counters()
    finally:
        svc.close_virtual()
    e = np.array(errs)
    rms, worst = float(np.sqrt(np.mean(e**2))), float(np.max(np.abs(e)))
    print(f"--sim-truth, virtual: altitude error against the vehicle rms {rms:.3f} m, max {worst:.3f} m")
    assert rms < 0.5 and worst < 1.2, (rms, worst)
    assert counters["platform"]["truth_lost_events"] == 1
    assert gate_entered["imu_lost"] == 1  # the service saw its IMU disappear, not a vehicle that froze
    assert counters["platform"]["truth_accepted"] == fake_simulator.instances[0].counters["truth_messages"]
    assert counters["service"]["i2c_errors"] > 0  # NACKs while the truth was lost
    assert svc.fusion.gate.state.value in ("gap_hold", "probation", "navigating")


def test_no_truth_at_start_is_a_startup_error_naming_the_url(monkeypatch: pytest.MonkeyPatch) -> None:
    class Silent(FakeSimulator):
        def wait_first(self, wait_s: float, have_truth: Any) -> bool:
            return False

    monkeypatch.setattr(simrig, "TruthLink", Silent)
    svc = Service(truth_cfg(), sim=True)
    with pytest.raises(StartupError, match=r"sim-truth udpin:127\.0\.0\.1:14999: no SIM_STATE"):
        svc.open_virtual(VirtualClock())


def test_the_command_line_flag_and_its_checks() -> None:
    import argparse

    p = argparse.ArgumentParser()
    add_arguments(p)
    cfg, _ = build_config(p.parse_args(["--sim", "--sim-truth", "udpin:127.0.0.1:14600"]))
    assert cfg.sim.truth.url == "udpin:127.0.0.1:14600" and cfg.sim.truth.rate_hz == 100.0
    with pytest.raises(ConfigError, match="only with --sim"):
        build_config(p.parse_args(["--sim-truth", "udpin:127.0.0.1:14600"]))
    with pytest.raises(ConfigError, match="not understood"):
        build_config(p.parse_args(["--sim", "--sim-truth", "tcp:nowhere"]))
    with pytest.raises(ConfigError, match="speed must be 1"):
        build_config(p.parse_args(["--sim", "--speed", "5", "--sim-truth", "udpin:127.0.0.1:14600"]))
    with pytest.raises(ConfigError, match="rate_hz"):
        build_config(p.parse_args(["--sim", "--sim-truth", "udpin:127.0.0.1:1", "--set", "sim.truth.rate_hz=0"]))
    assert math.isfinite(cfg.sim.truth.timeout_s)


def test_the_built_in_profile_standing_still_aligns_statically() -> None:
    # issue 28: the simulated board's vibration made the stillness test fail on the ground, so `hilnav --sim`
    # always aligned in flight; now the motors (and their vibration) start 5 s before the profile moves
    svc = Service(hconfig.from_dict({"mavlink": {"outputs": ["udpout:127.0.0.1:9"]}}), sim=True)
    svc.open_virtual(VirtualClock())
    try:
        svc.advance_virtual(12.0)
        assert svc.estimator.aligned_by == "static"
        assert svc.counters()["estimator"]["align_inflight"] == 0
    finally:
        svc.close_virtual()


def test_a_busy_loop_that_left_the_truth_unread_is_no_loss(fake_simulator: Any) -> None:
    # the alignment's one-off designs held the loop ~0.3 s against SITL: the messages waited in the socket
    svc = Service(truth_cfg(), sim=True)
    svc.open_virtual(VirtualClock())
    try:
        sim = fake_simulator.instances[0]
        svc.advance_virtual(5.0)
        sim.unread = (svc.clock.now(), svc.clock.now() + 0.4)
        svc.advance_virtual(1.0)
        counters = svc.counters()
    finally:
        svc.close_virtual()
    assert sim.pending_reads >= 1
    assert counters["platform"]["truth_lost_events"] == 0
    assert counters["service"]["i2c_errors"] == 0
