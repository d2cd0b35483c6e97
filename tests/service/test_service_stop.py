"""Stopping the service: SIGTERM -> the runtime stops -> the last samples in -> everything closed ->
the counters logged, exit status 0.

The stop is driven by events, not by a deadline: in-process, SIGTERM is raised when the service
reports READY=1, on the asyncio runtime ``hilnav`` uses (real signal handler, real threads); on the
virtual runtime, ``close_virtual`` takes the same path. How long a real stop takes is measured by
``hilnav bench --what service`` (``sigterm_stop_s``), not asserted here.
"""

from __future__ import annotations

import asyncio
import logging
import signal
import sys
import threading
from pathlib import Path

import pytest

from hilnav import config as hconfig
from hilnav.daemon import Service
from hilnav.replay.record import read_recording
from hilnav.samples import ImuSample
from sim.clock import VirtualClock


class Notifications:
    """sd_notify stand-in that records what was sent; ``on_ready`` runs when READY=1 is."""

    watchdog_interval_s = None

    def __init__(self, on_ready: object = None) -> None:
        self.sent: list[str] = []
        self.on_ready = on_ready
        self.closed_after: int | None = None  # how many fields had been sent when it was closed

    def notify(self, *fields: str) -> None:
        self.sent.extend(fields)
        if "READY=1" in fields and callable(self.on_ready):
            self.on_ready()

    def close(self) -> None:
        self.closed_after = len(self.sent)


def _cfg(tmp_path: Path, **sim: object) -> hconfig.HilnavConfig:
    return hconfig.from_dict({"mavlink": {"outputs": ["udpout:127.0.0.1:9"]}, "record": {"dir": str(tmp_path)},
                              "sim": dict(sim)}, "test")


def _check_shut_down(svc: Service, notes: Notifications, tmp_path: Path, messages: list[str]) -> None:
    # STOPPING=1 after READY=1, the notifier closed after it (nothing sent after STOPPING=1)
    assert notes.sent.index("READY=1") < notes.sent.index("STOPPING=1")
    assert notes.closed_after == len(notes.sent) and notes.sent[-1] == "STOPPING=1"
    # the recording finished, with every sample the drivers delivered up to the stop
    rec = svc.recorder
    assert rec is not None and rec.closed
    c = svc.counters()
    assert rec.counters()["dropped"] == 0 and rec.counters()["queued"] == 0
    imu = c["mpu6050"]["samples"] - c["service"]["imu_saturated"]
    assert imu > 0 and imu == svc.estimator.all_counters()["imu"]  # nothing left in the hand-off
    assert sum(1 for _ in read_recording(tmp_path, (ImuSample,))) == imu
    # and the counters logged last
    assert [m for m in messages if m.startswith("counters: ")], messages[-5:]


def test_sigterm_stops_the_asyncio_service_through_the_whole_path(tmp_path: Path,
                                                                  caplog: pytest.LogCaptureFixture) -> None:
    caplog.set_level(logging.INFO, "hilnav")
    handler_before, switch_before = signal.getsignal(signal.SIGTERM), sys.getswitchinterval()
    unhandled: list[bool] = []

    def sigterm() -> None:
        if signal.getsignal(signal.SIGTERM) == handler_before:  # no handler of the service's: the
            unhandled.append(True)  # default action would end this test process; stop it another way
            svc.runtime.stop()
        else:
            signal.raise_signal(signal.SIGTERM)

    notes = Notifications(on_ready=sigterm)
    svc = Service(_cfg(tmp_path, speed=20.0), sim=True, notifier=notes)

    async def main() -> int:
        # the timeout only keeps a broken stop from hanging the suite: the stop itself is the signal's
        return await asyncio.wait_for(svc.run(), timeout=300.0)

    assert asyncio.run(main()) == 0
    assert not unhandled, "the service installed no SIGTERM handler"
    messages = [r.getMessage() for r in caplog.records]
    assert "SIGTERM: stopping" in messages
    assert not any(m.startswith("--duration") for m in messages)  # it was the signal that stopped it
    _check_shut_down(svc, notes, tmp_path, messages)
    # the worker threads (the noise-learning executor's too) are gone, the process as it was: signal
    # handler, switch interval (the runtime sets none: hilnav.service.runtime)
    assert not [t.name for t in threading.enumerate() if t.name.startswith("hilnav-")]
    assert signal.getsignal(signal.SIGTERM) == handler_before
    assert sys.getswitchinterval() == switch_before
    assert svc.runtime.fault_counts() == {}


def test_close_virtual_takes_the_same_shutdown_path(tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    caplog.set_level(logging.INFO, "hilnav")
    notes = Notifications()
    svc = Service(_cfg(tmp_path), sim=True, notifier=notes)
    svc.open_virtual(VirtualClock())
    svc.advance_virtual(12.0)  # aligned (READY=1) at 10 s
    assert "STOPPING=1" not in notes.sent
    svc.close_virtual()
    _check_shut_down(svc, notes, tmp_path, [r.getMessage() for r in caplog.records])
