"""Record in `hilnav --sim`, replay the recording: the same output bit for bit with the same settings."""

from __future__ import annotations

import numpy as np

from hilnav.nav import NavConfig
from hilnav.replay.detect import load_log
from hilnav.replay.run import run_mode

from .conftest import hilnav_process


def test_sim_recording_replays_bit_for_bit(tmp_path, udp_port):
    rec = tmp_path / "rec"
    # the configured noise: the gains a service learns at its alignment ([service] noise = "auto") are not
    # in the recording, so a replay with the config's would differ from the first fix after alignment on
    with hilnav_process("--sim", "--speed", "10", "--duration", "70", "--record", str(rec), "--mode", "tanh",
                        "--set", "service.noise=\"config\"",
                        "--mavlink", f"udpout:127.0.0.1:{udp_port}") as p:
        out, _ = p.communicate(timeout=120)
    assert p.returncode == 0, out[-3000:]
    log = load_log(rec)
    assert log.format == "hilnav"
    assert log.reference is not None and log.reference.t_s.size > 100
    res = run_mode(log.samples, NavConfig(mode="tanh"))
    # every solution the service streamed/recorded is reproduced exactly by the replay at the same time
    idx = np.searchsorted(res.t_s, log.reference.t_s)
    assert np.all(res.t_s[idx] == log.reference.t_s)
    assert np.array_equal(res.alt_m[idx], log.reference.alt_m)
    assert np.array_equal(res.vz_down_mps[idx], log.reference.vz_down_mps)
    # and a different setting gives a different answer (the comparison can fail)
    other = run_mode(log.samples, NavConfig(mode="tanh", c1=0.5))
    j = np.searchsorted(other.t_s, log.reference.t_s)
    assert not np.array_equal(other.alt_m[j], log.reference.alt_m)
