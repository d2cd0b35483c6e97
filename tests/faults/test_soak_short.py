"""The soak run in CI: the fault plan compressed into a few simulated minutes (every kind happens)."""

from __future__ import annotations

import io

from hilnav.soak import Soak, format_report

from .conftest import build_cfg


def test_short_soak_counts_every_injected_fault_and_stays_on_the_truth() -> None:
    out = io.StringIO()
    # the defaults (nav, simulators, learnt noise): worst 0.55 m / 0.29 m/s, rms 0.18 m / 0.07 m/s (kalman;
    # every mode within 0.71 m / 0.48 m/s, rms 0.24 m / 0.15 m/s: docs/faults.md "Tests")
    cfg = build_cfg()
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
    # the rms over the same checks, bounded on its own (a worst case alone lets a biased run pass)
    assert 0.0 < res.rms_alt_err_m < 0.4 and 0.0 < res.rms_vz_err_mps < 0.25
    assert f"RMS {res.rms_vz_err_mps:.3f} m/s" in report
    assert "verdict: PASS" in report and "[soak] t=60 s" in out.getvalue()
