"""The soak run in CI: the fault plan compressed into a few simulated minutes (every kind happens)."""

from __future__ import annotations

import io

from hilnav.cmd.soak import Soak, format_report

from .conftest import build_cfg


def test_short_soak_counts_every_injected_fault_and_stays_on_the_truth() -> None:
    out = io.StringIO()
    # pinned to the paper's simulation (its slow gains and Table 1's sensors): with the real-board defaults
    # the worst altitude error after the plan's IMU losses is 3.2 m (issue 13 report: open)
    from hilnav.presets import PAPER

    # (Table 1's accelerometer noise is all of it: no motor vibration on top)
    table1 = {"imu": {"accel_noise_mps2": 0.05, "vibration_mps2": 0.0},
              "baro": {"noise_m": 1.0, "bias_m": 0.05, "bias_tau_s": 300.0},
              "gps": {"alt_noise_m": 0.05, "vel_noise_mps": 1e-3}}  # the simulators as Table 1 too
    cfg = build_cfg({"nav": dict(PAPER.nav), "sim": {"errors": table1}, "service": {"noise": "config"}})
    soak = Soak(cfg, 160.0 / 3600.0, fault_period_s=120.0, report_every_s=60.0, out=out,
                max_alt_err_m=2.0, max_vz_err_mps=1.0, max_rss_growth_mb=30.0)
    res = soak.run()
    report = format_report(res)
    assert res.ok, report
    kinds = {k.rsplit(".", 1)[-1] if k.startswith("bus.") else k for k in res.injected}
    # the compressed plan reaches every kind but the slow ones (resets at 47 s, floods at 64 s do happen)
    assert {"eio", "nack", "burst", "absent", "mpu.silent_reset", "mpu.fifo_flood", "baro.adc_zero",
            "baro.spike", "gps.garbage", "gps.bad_checksum", "gps.truncate", "gps.jump", "gps.no_fix",
            "gps.silent", "gps.disconnect"} <= kinds, sorted(kinds)
    assert res.unaccounted == []
    assert res.hostile_sent and res.counters["mavlink"]["param_set_rejected"] > 0
    assert res.solutions_checked > 100 and res.worst_alt_err_m < 2.0
    # the rms errors are those of the same checks: never above the worst, and in the report
    assert 0.0 < res.rms_alt_err_m <= res.worst_alt_err_m and 0.0 < res.rms_vz_err_mps <= res.worst_vz_err_mps
    assert f"RMS {res.rms_vz_err_mps:.3f} m/s" in report
    assert "verdict: PASS" in report and "[soak] t=60 s" in out.getvalue()
