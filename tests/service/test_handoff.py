"""The hand-off between the I2C worker and the fusion step: when the loop is woken, and what it takes."""

from __future__ import annotations

from dataclasses import dataclass

from hilnav.service.handoff import HANDOFF_MAX_S, Handoff


@dataclass
class S:
    t_s: float


class Rig:
    def __init__(self) -> None:
        self.now = 0.0
        self.next_instant_s = 0.05
        self.wakes = 0
        self.h = Handoff(lambda: self.now, self._wake, lambda: self.next_instant_s)

    def _wake(self) -> None:
        self.wakes += 1


def test_samples_wait_until_they_reach_the_next_output_instant() -> None:
    r = Rig()
    assert r.h.offer([S(0.010), S(0.015)]) is False and r.wakes == 0
    assert r.h.offer([S(0.020), S(0.050)]) is True and r.wakes == 1
    assert r.h.offer([S(0.055)]) is False and r.wakes == 1  # already queued: one wake-up is enough
    held, gap = r.h.take()
    assert [s.t_s for s in held] == [0.010, 0.015, 0.020, 0.050, 0.055] and gap is False
    assert r.h.take() == ([], False)


def test_the_oldest_never_waits_longer_than_the_limit() -> None:
    r = Rig()
    r.next_instant_s = 10.0  # no output instant ahead (e.g. the streams are off)
    r.h.offer([S(0.0)])
    r.now = HANDOFF_MAX_S - 0.001
    assert r.h.offer([S(0.01)]) is False
    r.now = HANDOFF_MAX_S
    assert r.h.offer([S(0.02)]) is True


def test_an_imu_gap_wakes_the_loop_at_once_and_is_taken_with_the_samples() -> None:
    r = Rig()
    r.next_instant_s = 10.0
    assert r.h.offer([S(0.0)], gap=True) is True
    held, gap = r.h.take()
    assert len(held) == 1 and gap is True
    assert r.h.offer([S(0.1)]) is False  # the gap was taken with them
