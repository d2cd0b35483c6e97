"""``hilnav montecarlo`` end to end on a small scenario: JSON shape and reproducibility, overrides,
errors, the sweep, the figures and the progress bar."""

from __future__ import annotations

import io
import json

import pytest

from hilnav.cli import main
from hilnav.cmd.montecarlo import ProgressBar
from hilnav.configload import EX_CONFIG
from hilnav.study import bench

SMALL = ["montecarlo", "--runs", "3", "--duration-s", "60", "--outages", "30:45", "--no-progress"]


def test_json_has_the_documented_shape_and_is_reproducible(tmp_path, capsys):
    a, b = tmp_path / "a.json", tmp_path / "b.json"
    assert main([*SMALL, "--seed", "5", "--json", str(a)]) == 0
    table = capsys.readouterr().out
    assert "constant" in table and "kalman" in table and "outage:" in table
    assert main([*SMALL, "--seed", "5", "--json", str(b)]) == 0
    assert a.read_bytes() == b.read_bytes()
    rep = json.loads(a.read_text())
    assert rep["runs"] == 3 and rep["seed"] == 5
    assert set(rep["modes"]) == {"constant", "tanh", "sinh", "kalman", "constant-designed", "sinh-paper-kf",
                                 "optimum"}
    assert rep["model_mismatch"] == [] and rep["refused"] == []
    assert set(rep["exact"]) == {"constant", "kalman", "constant-designed", "optimum"}
    for name, per in rep["nees"].items():
        assert set(per) == {"whole", "gps", "outage"}, name
    for mode in rep["modes"].values():
        for window in ("whole", "outage"):
            for q in ("altitude_m", "velocity_mps"):
                s = mode[window][q]
                assert set(s) == {"max", "min", "rms"} and s["min"] <= s["max"] and s["rms"] > 0
                imp = mode["improvement"][window][q]
                assert imp["ci_low"] <= imp["mean"] <= imp["ci_high"]
    assert rep["scenario"]["outages"] == [[30.0, 45.0]]
    assert rep["scenario"]["profile"]["duration_s"] == 60.0
    assert rep["paper_table2"]["sinh"]["altitude_m"]["rms"] == 0.78


def test_set_rows_and_dmax_reach_the_scenario(tmp_path, capsys):
    out = tmp_path / "r.json"
    args = [*SMALL, "--rows", "constant,sinh", "--dmax-m", "1.5", "--set", "errors.baro.noise_m=0.5",
            "--set", "rates.gps_velocity=false", "--json", str(out)]
    assert main(args) == 0
    rep = json.loads(out.read_text())
    assert list(rep["modes"]) == ["constant", "sinh", "optimum"]
    sc = rep["scenario"]
    assert sc["nav"]["dmax_m"] == 1.5 and sc["errors"]["baro"]["noise_m"] == 0.5
    assert sc["rates"]["gps_velocity"] is False


def test_json_to_stdout_stays_pure(capsys):
    assert main([*SMALL, "--json", "-"]) == 0
    captured = capsys.readouterr()
    assert json.loads(captured.out)["runs"] == 3
    assert "constant" in captured.err


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--set", "errors.baro.nosie_m=1"], "errors.baro.nosie_m"),
        (["--set", "novalue"], "expected KEY=VALUE"),
        (["--rows", "constant,cubic"], "no row named ['cubic']"),
        (["--rows", "sinh"], "reference_row = 'constant' is not a row"),
        (["--outages", "30-45"], "expected START:END"),
        (["--sweep-outage", "10:50:10"], "does not fit"),
        (["--sweep-outage", "10:5"], "START:STOP:STEP"),
        (["--sweep", "nav.dmax_m"], "expected KEY=START:STOP:STEP"),
        (["--sweep", "nav.dmax_n=1:2:1"], "nav.dmax_n"),
    ],
)
def test_bad_input_is_a_config_error_naming_the_thing(extra, message, capsys):
    assert main([*SMALL, *extra]) == EX_CONFIG
    assert message in capsys.readouterr().err


def test_dump_scenario_round_trips(tmp_path, capsys):
    assert main([*SMALL, "--seed", "9", "--dump-scenario"]) == 0
    path = tmp_path / "s.toml"
    path.write_text(capsys.readouterr().out)
    a, b = tmp_path / "a.json", tmp_path / "b.json"
    assert main([*SMALL, "--seed", "9", "--json", str(a)]) == 0
    assert main(["montecarlo", "--scenario", str(path), "--no-progress", "--json", str(b)]) == 0
    assert a.read_bytes() == b.read_bytes()


def test_sweep(tmp_path, capsys):
    out = tmp_path / "sweep.json"
    assert main([*SMALL, "--sweep-outage", "5:10:5", "--json", str(out), "--plot", str(tmp_path)]) == 0
    text = capsys.readouterr().out
    assert "outage rms, altitude (m)" in text
    rep = json.loads(out.read_text())
    assert rep["sweep"]["key"] == "outage_length_s"
    assert [p["value"] for p in rep["sweep"]["points"]] == [5.0, 10.0]
    assert rep["sweep"]["points"][1]["outages"] == [[30.0, 40.0]]
    assert (tmp_path / "sweep.png").stat().st_size > 1000


def test_sweep_any_key(tmp_path, capsys):
    out = tmp_path / "sweep.json"
    assert main([*SMALL, "--rows", "constant,sinh", "--sweep", "nav.dmax_m=1:2:1", "--json", str(out)]) == 0
    assert "nav.dmax_m" in capsys.readouterr().out
    points = json.loads(out.read_text())["sweep"]["points"]
    assert [p["value"] for p in points] == [1.0, 2.0]
    # the constant row does not use Dmax and sees the same draws at every point: identical figures
    assert points[0]["modes"]["constant"] == points[1]["modes"]["constant"]
    assert points[0]["modes"]["sinh"] != points[1]["modes"]["sinh"]


def test_rows_are_chosen_before_their_configs_are_checked(capsys):
    # Dmax = 3 m makes the sinh outage set unstable (C1KF (C2KF - c0) < C3), but no sinh row is asked for
    assert main([*SMALL, "--rows", "constant,tanh", "--dmax-m", "3"]) == 0


def test_figures_are_written(tmp_path, capsys):
    assert main([*SMALL, "--plot", str(tmp_path)]) == 0
    for name in ("profile", "rms_tanh", "rms_sinh", "rms_kalman", "rms_adaptive", "rms_all"):
        assert (tmp_path / f"{name}.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


class _Tty(io.StringIO):
    def __init__(self, tty: bool) -> None:
        super().__init__()
        self.tty = tty

    def isatty(self) -> bool:
        return self.tty


def test_progress_bar_only_on_a_terminal():
    for tty, expect in ((True, True), (False, False)):
        stream = _Tty(tty)
        bar = ProgressBar(stream, True, "mc")
        bar(0.5)
        bar(1.0)
        bar.close()
        assert ("\rmc [" in stream.getvalue()) is expect
        assert ("100%" in stream.getvalue()) is expect
    off = _Tty(True)
    ProgressBar(off, False, "mc")(0.5)
    assert off.getvalue() == ""


def test_bench_reports_its_figures():
    fig = bench.run(runs=2, duration_s=20.0)
    assert fig["batch_elements"] == 12 and fig["imu_steps"] == 2000  # 6 default rows x 2 runs
    assert fig["wall_s"] > 0 and fig["element_steps_per_s"] > 0
    # the fixed cost's floor: the same study at the fewest runs a study takes, on the same cores
    assert fig["floor_runs"] == 2 and fig["floor_wall_s"] > 0
    assert "parallel_floor_s" not in fig  # no cores yardstick given: no floor claimed
    assert set(fig["outage_alt_rms_m"]) == {"constant", "tanh", "sinh", "kalman", "constant-designed",
                                            "sinh-paper-kf", "optimum"}


def test_bench_judges_the_budget_against_the_cores_floor_it_measured():
    """With a cores yardstick, the figures carry what it measured before and after the timed studies and
    the wall time no cut of the one-process work goes under on those cores."""
    calls = []

    def cores(jobs: int) -> dict:
        calls.append(jobs)
        return {"jobs": jobs, "speedup": 1.2 if len(calls) == 1 else 1.6}

    fig = bench.run(runs=2, duration_s=20.0, cores=cores)
    assert calls == [fig["jobs"], fig["jobs"]]
    assert [c["speedup"] for c in fig["cores_before_after"]] == [1.2, 1.6]
    assert fig["core_speedup"] == pytest.approx(1.4)
    assert fig["parallel_floor_s"] == pytest.approx(fig["one_process_s"] / 1.4)
    assert fig["budget_under_parallel_floor"] is (fig["budget_s"] < fig["parallel_floor_s"])
