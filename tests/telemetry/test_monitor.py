"""`hilnav monitor`: the terminal ground station, on its own and against a component on loopback UDP."""

from __future__ import annotations

import io
import json
import socket
import threading
import time
from typing import Any

import pytest

from hilnav.cli import main
from hilnav.cmd.monitor import Monitor, SourceState, monitor
from hilnav.telemetry import encode
from hilnav.telemetry.component import MavlinkComponent
from hilnav.telemetry.config import MavlinkConfig, StreamRates
from hilnav.telemetry.health import Health, SensorHealth

OK = SensorHealth(True, True, True)


def parsed(gcs_cls: Any, msg: Any, src: tuple[int, int] = (42, 191)) -> Any:
    tx = gcs_cls(*src)
    return gcs_cls().parse([tx.pack(msg)])[0]


def test_state_from_the_default_streams(gcs_cls: Any, sol: Any) -> None:
    s = sol()
    health = Health(imu=OK, baro=SensorHealth(True, True, False), gps=SensorHealth(False, False, False),
                    navigating=True, booting=False)
    msgs = [
        encode.heartbeat("onboard", health.system_status),
        encode.sys_status(health, 0, 0.0),
        encode.local_position_ned(s, 500.0),
        encode.estimator_status(s),
        *encode.named_value_floats(s),
        encode.altitude(s, 500.0),
    ]
    mon = Monitor()
    fresh = [mon.update(parsed(gcs_cls, m)) for m in msgs]
    assert fresh[-1] and not any(fresh[:-1])
    st = mon.shown
    assert st is not None and mon.source == (42, 191)
    d = st.as_dict()
    assert d["alt_m"] == pytest.approx(512.25) and d["alt_rel_m"] == pytest.approx(12.25)
    assert d["alt_std_m"] == pytest.approx(0.4) and d["climb_mps"] == pytest.approx(1.5)
    assert d["vz_std_mps"] == pytest.approx(0.05)
    assert d["gps"] == "valid" and d["state"] == "CRITICAL"
    assert d["sensors"] == {"imu": "ok", "baro": "LOST", "gps": "absent"}
    line = st.line(mon.source)
    assert "alt   512.25 m ±0.40" in line and "climb  +1.50 m/s ±0.050" in line and "baro LOST" in line


def test_odometry_and_bench_fallbacks(gcs_cls: Any, sol: Any) -> None:
    st = SourceState()
    st.update(parsed(gcs_cls, encode.odometry(sol(vz_down_mps=2.0, vz_std_mps=0.2), 500.0)))
    assert st.climb_mps == pytest.approx(-2.0) and st.vz_std_mps == pytest.approx(0.2)
    bench = SourceState()
    assert bench.update(parsed(gcs_cls, encode.global_position_int(sol(), 500.0)))
    assert bench.alt_m == pytest.approx(512.25) and bench.climb_mps == pytest.approx(1.5)


def test_monitor_filters_by_source(gcs_cls: Any, sol: Any) -> None:
    mon = Monitor(sysid=7)
    assert not mon.update(parsed(gcs_cls, encode.altitude(sol(), 500.0), src=(42, 191)))
    assert mon.update(parsed(gcs_cls, encode.altitude(sol(), 500.0), src=(7, 191)))
    assert mon.source == (7, 191)


def free_port() -> int:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = int(s.getsockname()[1])
    s.close()
    return port


def drive(comp: MavlinkComponent, sol: Any, monitor_thread: threading.Thread, max_iter: int = 1500) -> None:
    """Tick the component on virtual time (streams due every iteration) until the monitor is done: after
    each tick, wait for the monitor's thread to end, at most 2 ms (it reads on its own socket meanwhile)."""
    comp.open()
    comp.set_health(Health(imu=OK, baro=OK, gps=OK, navigating=True, booting=False))
    t = 0.0
    for _ in range(max_iter):
        if not monitor_thread.is_alive():
            break
        t += 0.05
        comp.publish(sol(t_s=t, alt_m=500.0 + t))
        comp.tick(t)
        monitor_thread.join(0.002)
    comp.close()


def test_monitor_against_a_component_on_loopback(sol: Any) -> None:
    port = free_port()
    comp = MavlinkComponent(
        MavlinkConfig(system_id=42, outputs=[f"udpout:127.0.0.1:{port}"], rates=StreamRates(named_value_float=20)),
        [],
        clock=time.monotonic,
    )
    out, err = io.StringIO(), io.StringIO()
    rc: list[int] = []
    th = threading.Thread(
        target=lambda: rc.append(
            monitor(f"udpin:127.0.0.1:{port}", count=3, duration_s=10.0, interval_s=0.0, as_json=True,
                    out=out, err=err)
        )
    )
    th.start()
    drive(comp, sol, th)
    th.join(5.0)
    assert rc == [0], err.getvalue()
    lines = [json.loads(x) for x in out.getvalue().splitlines()]
    assert len(lines) == 3
    last = lines[-1]
    assert last["source"] == [42, 191]
    assert last["alt_m"] > 500.0 and last["alt_std_m"] == pytest.approx(0.4)
    assert last["climb_mps"] == pytest.approx(1.5)
    assert [x["time_usec"] for x in lines] == sorted(x["time_usec"] for x in lines)


def test_cli_monitor_text_output(sol: Any, capsys: pytest.CaptureFixture[str]) -> None:
    port = free_port()
    comp = MavlinkComponent(MavlinkConfig(system_id=5, outputs=[f"udpout:127.0.0.1:{port}"]), [], time.monotonic)
    rc: list[int] = []
    argv = ["monitor", f"udpin:127.0.0.1:{port}", "--count", "2", "--duration", "10", "--interval", "0"]
    th = threading.Thread(target=lambda: rc.append(main(argv)))
    th.start()
    drive(comp, sol, th)
    th.join(5.0)
    assert rc == [0]
    text = capsys.readouterr().out.splitlines()
    assert len(text) == 2 and all(t.startswith("[5:191 ACTIVE] alt") for t in text)
    assert "imu ok  baro ok  gps ok" in text[-1]


def test_monitor_reports_silence_and_bad_urls() -> None:
    out, err = io.StringIO(), io.StringIO()
    assert monitor(f"udpin:127.0.0.1:{free_port()}", duration_s=0.2, out=out, err=err) == 1
    assert "no hilnav navigation stream heard" in err.getvalue()
    assert monitor("udpin:127.0.0.1:99999", duration_s=0.1, out=out, err=err) == 2
    assert monitor("udpin:127.0.0.1:1", count=0, out=out, err=err) == 2
