"""Fusion: every sample and published solution to every sink, a failing sink counted."""

from __future__ import annotations

from typing import Any

from hilnav import config as hconfig
from hilnav.samples import FIX_3D, PHASE_NAV, BaroSample, GpsFix, ImuSample
from hilnav.sdnotify import Notifier
from hilnav.service.board import Board
from hilnav.service.builder import Parts, health_monitor
from hilnav.service.fusion import EstimatorSlot, Fusion, FusionPolicy
from hilnav.service.health import Watchdog
from hilnav.service.runtime import VirtualRuntime
from sim.clock import VirtualClock


class Collecting:
    """A sink that keeps what it is given; ``fail`` makes every call raise, as a broken link would."""

    name = "collect"

    def __init__(self, fail: bool = False) -> None:
        self.fail = fail
        self.samples: list[Any] = []
        self.solutions: list[Any] = []
        self.healths: list[Any] = []
        self.restarts = 0

    def _check(self) -> None:
        if self.fail:
            raise OSError(5, "Input/output error")

    def sample(self, s: Any, now_s: float) -> None:
        self._check()
        self.samples.append(s)

    def solution(self, sol: Any, now_s: float) -> bool:
        self._check()
        self.solutions.append(sol)
        return True

    def health(self, h: Any) -> None:
        self._check()
        self.healths.append(h)

    def restarted(self) -> None:
        self._check()
        self.restarts += 1


def _fusion(sinks: list[Any]) -> tuple[Fusion, VirtualClock]:
    cfg = hconfig.from_dict({}, "test")
    parts = Parts(platform=Board(cfg))
    clock = VirtualClock()
    health = health_monitor(cfg, parts)
    rt = VirtualRuntime(clock, 0.01)
    policy = FusionPolicy(out_period_s=lambda: 0.05, at_instants=False)
    return Fusion(EstimatorSlot(cfg.nav), clock, sinks, policy, health=health,
                  watchdog=Watchdog(Notifier(), clock.now, lambda: 0), runtime=rt), clock


def _still(t0_s: float, n: int) -> list[Any]:
    """``n`` samples of a vehicle at rest at 200 Hz (IMU), a baro sample every fourth, a GPS fix every 20th."""
    out: list[Any] = []
    for i in range(n):
        t = t0_s + i * 0.005
        out.append(ImuSample(t, 0.0, 0.0, -9.80665, 0.0, 0.0, 0.0))
        if i % 4 == 0:
            out.append(BaroSample(t, 101325.0, 20.0, 0.0))
        if i % 20 == 0:
            out.append(GpsFix(t, FIX_3D, 47.0, 8.0, 0.0, num_sv=10, hdop=0.8, vdop=1.0))
    return out


def test_every_sink_gets_every_sample_in_order_and_the_solutions_once_navigating() -> None:
    a, b = Collecting(), Collecting()
    fusion, clock = _fusion([a, b])
    for k in range(300):  # 15 s: the 10 s static alignment, then navigating
        clock.advance(0.05)
        fusion.ingest(_still(k * 0.05, 10))
    assert a.samples == b.samples and len(a.samples) == fusion.stats.samples_in
    assert [s.t_s for s in a.samples] == sorted(s.t_s for s in a.samples)
    assert fusion.estimator.phase == PHASE_NAV and fusion.stats.solutions > 0
    assert len(a.solutions) == len(b.solutions) == fusion.stats.solutions  # withheld ones reach no sink
    assert fusion.stats.latency_ms  # a sink said the solution went out: its latency is measured
    fusion.update_health()
    assert len(a.healths) == len(b.healths) > 0
    fusion.restart()  # a HIL reset: a new estimator, aligning; the sinks start over
    assert a.restarts == b.restarts == 1 and fusion.estimator.phase != PHASE_NAV


def test_a_failing_sink_is_counted_and_the_others_still_get_everything() -> None:
    bad, good = Collecting(fail=True), Collecting()
    fusion, clock = _fusion([bad, good])
    for k in range(300):
        clock.advance(0.05)
        fusion.ingest(_still(k * 0.05, 10))
    assert good.solutions and fusion.stats.sink_errors >= len(good.solutions)
    # the failing sink is first: each sample's fan-out stops at it, each solution's goes on to the next
    assert len(good.solutions) == fusion.stats.solutions
