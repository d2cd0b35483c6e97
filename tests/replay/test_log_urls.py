"""Logs named by a URL (hilnav.replay.fetch): read the same as by path, cached atomically and revalidated,
and every way a download fails gives an error naming the URL; ``hilnav evaluate URL --jobs 2`` is the
evaluation of the path but for the log's name.

The server is ``http.server`` in a thread on 127.0.0.1 (port 0), serving files written by the test; the
handlers that hold a reply back wait on events, never on the clock."""

from __future__ import annotations

import json
import os
import shutil
import socket
import threading
from collections.abc import Iterator
from functools import partial
from http.server import SimpleHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from typing import Any

import pytest

from hilnav.cli import main
from hilnav.cmd.calibrate import capture_sim_static
from hilnav.logdata import LogData
from hilnav.replay import fetch
from hilnav.replay.detect import LogFormatError, load_log
from hilnav.replay.fetch import TIMEOUT_ENV, FetchError, cache_dir, configured_timeout_s, local_path
from hilnav.replay.record import Recorder, recording_files
from tests.calib.synthlog import synth_log
from tests.replay.test_dataflash import _text_dataflash
from tests.replay.test_evaluate_parallel import without_wall

FLIGHTS = Path(__file__).resolve().parents[3] / "shared" / "data" / "flights"
SMALLEST = "pxf_copter_8-10-2014_10.BIN"


class Server(ThreadingHTTPServer):
    daemon_threads = True

    def __init__(self, root: Path) -> None:
        super().__init__(("127.0.0.1", 0), partial(Handler, directory=str(root)))
        self.root = root
        self.requests: list[tuple[str, int]] = []  # (path, status) of every answer
        self.release = threading.Event()  # lets the handlers that hold their reply back go on
        self.half_sent = threading.Event()

    def url(self, name: str) -> str:
        return f"http://127.0.0.1:{self.server_address[1]}/{name}"


class Handler(SimpleHTTPRequestHandler):
    """Files of the root, and three that misbehave: ``/truncated/NAME`` (a Content-Length the body does
    not reach), ``/silent/NAME`` (no answer until released), ``/gated/NAME`` (half the body, then the rest
    once released)."""

    server: Server

    def log_message(self, format: str, *args: Any) -> None:
        pass

    def log_request(self, code: int | str = "-", size: int | str = "-") -> None:
        self.server.requests.append((self.path, int(code)))

    def do_GET(self) -> None:
        kind, _, name = self.path.lstrip("/").partition("/")
        if kind == "silent":
            self.server.release.wait(30)
            return
        if kind not in ("truncated", "gated"):
            super().do_GET()
            return
        body = (self.server.root / name).read_bytes()
        self.send_response(200)
        self.send_header("Content-Type", "application/octet-stream")
        self.send_header("Content-Length", str(len(body)))
        self.end_headers()
        self.wfile.write(body[: len(body) // 2])
        self.wfile.flush()
        if kind == "gated":
            self.server.half_sent.set()
            self.server.release.wait(30)
            self.wfile.write(body[len(body) // 2:])
        self.close_connection = True


@pytest.fixture
def server(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Iterator[Server]:
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))  # the workers inherit it
    monkeypatch.delenv(TIMEOUT_ENV, raising=False)
    root = tmp_path / "served"
    root.mkdir()
    srv = Server(root)
    thread = threading.Thread(target=srv.serve_forever, kwargs={"poll_interval": 0.01}, daemon=True)
    thread.start()
    try:
        yield srv
    finally:
        srv.release.set()
        srv.shutdown()
        srv.server_close()
        thread.join(10)


def _recording(directory: Path, seed: int) -> Path:
    """A one-file hilnav recording of a synthetic flight (160 s: ground, climb, oscillation)."""
    log = synth_log(seed=seed, duration_s=160.0, flight_accel_noise_mps2=0.3)
    with Recorder(directory, fsync_interval_s=None, clock=lambda: 0.0) as rec:
        for s in log.samples:
            rec.write(s)
    (path,) = recording_files(directory)
    return path


def _served_recording(srv: Server, name: str, seed: int) -> Path:
    path = _recording(srv.root.parent / f"rec-{name}", seed)
    return Path(shutil.copyfile(path, srv.root / name))


def _same(a: LogData, b: LogData) -> None:
    assert a.format == b.format
    assert [repr(s) for s in a.samples] == [repr(s) for s in b.samples]
    assert a.counters == b.counters and a.rates_hz == b.rates_hz and a.notes == b.notes


def _cached() -> list[str]:
    return sorted(p.name for p in cache_dir().iterdir()) if cache_dir().exists() else []


def test_a_recording_by_url_is_the_recording_by_path_and_is_revalidated(server: Server) -> None:
    path = _served_recording(server, "flight.hrec", 1)
    url = server.url("flight.hrec")
    by_path = load_log(path)
    by_url = load_log(url)
    _same(by_url, by_path)
    assert by_url.path == url and by_path.path == str(path)
    again = load_log(url)  # the copy is kept, and the server asked whether it changed
    _same(again, by_path)
    assert server.requests == [("/flight.hrec", 200), ("/flight.hrec", 304)]
    assert not [n for n in _cached() if n.endswith(".part")]


def test_a_log_changed_on_the_server_is_fetched_again(server: Server) -> None:
    path = _served_recording(server, "flight.hrec", 1)
    url = server.url("flight.hrec")
    first = load_log(url)
    other = _recording(server.root.parent / "other", 2)
    shutil.copyfile(other, path)
    st = path.stat()
    os.utime(path, (st.st_atime, st.st_mtime + 10.0))  # Last-Modified has whole seconds
    second = load_log(url)
    _same(second, load_log(other))
    assert [repr(s) for s in second.samples] != [repr(s) for s in first.samples]
    assert [code for _, code in server.requests] == [200, 200]


def test_validators_are_trusted_only_with_the_copy_they_came_with(server: Server) -> None:
    """A copy another worker renamed over the cache file (another inode), or a copy deleted, is fetched
    whole again rather than revalidated with validators that may be another version's."""
    _served_recording(server, "flight.hrec", 1)
    url = server.url("flight.hrec")
    first = local_path(url)
    other = first.with_name("other")
    shutil.copyfile(first, other)
    os.replace(other, first)  # the same bytes, another file: as a second worker's download leaves it
    local_path(url)
    local_path(url)
    first.unlink()  # the cache cleared by hand: the validators stay, the copy is gone
    assert local_path(url).read_bytes() == (server.root / "flight.hrec").read_bytes()
    assert [code for _, code in server.requests] == [200, 200, 304, 200]


def test_a_text_dataflash_log_by_http_and_by_file_url(server: Server) -> None:
    path = server.root / "flight.log"
    _text_dataflash(path, with_origin=True)
    by_path = load_log(path)
    for url in (server.url("flight.log"), path.as_uri()):
        by_url = load_log(url)
        _same(by_url, by_path)
        assert by_url.path == url and by_url.format == "dataflash"


def test_the_extension_of_the_url_is_the_one_checked(server: Server) -> None:
    path = server.root / "flight.ulg"
    _text_dataflash(path, with_origin=True)
    log = load_log(server.url("flight.ulg?token=1"))
    assert "the content is dataflash, whatever the extension .ulg says" in log.notes


def test_http_404_names_the_url(server: Server) -> None:
    url = server.url("missing.bin")
    with pytest.raises(FetchError, match=r"missing\.bin: HTTP 404 .*check the URL; the URL must be reachable"):
        load_log(url)
    assert _cached() == []


def test_a_truncated_download_is_refused_and_not_cached(server: Server) -> None:
    path = _served_recording(server, "flight.hrec", 1)
    size = path.stat().st_size
    url = server.url("truncated/flight.hrec")
    with pytest.raises(FetchError, match=rf"truncated/flight\.hrec: the download stopped after {size // 2} of "
                                         rf"{size} bytes \(Content-Length\)"):
        load_log(url)
    assert _cached() == []  # neither a half copy nor a .part left behind


def test_a_half_downloaded_log_is_never_where_a_reader_looks(server: Server, monkeypatch: pytest.MonkeyPatch) -> None:
    """While the body is on its way it is only in a .part file of that download; the copy appears whole."""
    path = _served_recording(server, "flight.hrec", 1)
    url = server.url("gated/flight.hrec")
    # the server has sent half the body before the download thread has made its .part file: wait for both
    part_made = threading.Event()
    make_part = fetch._part_file

    def noting_part(p: Path) -> tuple[Any, Path]:
        made = make_part(p)
        part_made.set()
        return made

    monkeypatch.setattr(fetch, "_part_file", noting_part)
    got: list[Any] = []
    reader = threading.Thread(target=lambda: got.append(local_path(url)))
    reader.start()
    assert server.half_sent.wait(10) and part_made.wait(10)
    names = _cached()
    assert names and all(n.endswith(".part") for n in names)
    server.release.set()
    reader.join(10)
    assert got and got[0].read_bytes() == path.read_bytes()
    assert not [n for n in _cached() if n.endswith(".part")]


def test_a_silent_server_times_out_after_the_configured_time(server: Server,
                                                             monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv(TIMEOUT_ENV, "0.2")
    with pytest.raises(FetchError, match=rf"no answer from 127\.0\.0\.1:\d+ within 0\.2 s; .*raise {TIMEOUT_ENV}"):
        load_log(server.url("silent/flight.bin"))


@pytest.mark.parametrize("text", ["abc", "0", "-1", "1e9", "nan"])
def test_a_timeout_outside_its_range_is_refused(monkeypatch: pytest.MonkeyPatch, text: str) -> None:
    monkeypatch.setenv(TIMEOUT_ENV, text)
    with pytest.raises(ValueError, match=rf"{TIMEOUT_ENV}='{text}': expected seconds within"):
        configured_timeout_s()


def test_an_unreachable_host_names_the_url() -> None:
    with socket.socket() as s:  # a port nobody listens on: bound, then released
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    url = f"http://127.0.0.1:{port}/flight.bin"
    with pytest.raises(OSError, match=rf"{url}: cannot reach 127\.0\.0\.1:{port}: .*reachable from every worker"):
        load_log(url)


def test_a_recording_directory_cannot_be_a_url(server: Server) -> None:
    _recording(server.root / "rec", 1)
    with pytest.raises(FetchError, match="a directory cannot be read from a URL"):
        load_log(server.url("rec/"))
    # without the slash the server redirects to its listing of the directory: an HTML page
    with pytest.raises(FetchError, match=r"HTML page.*a hilnav recording directory cannot be read from a URL"):
        load_log(server.url("rec"))


def test_a_file_url_names_a_local_file_or_directory(tmp_path: Path) -> None:
    rec = tmp_path / "rec"
    _recording(rec, 1)
    _same(load_log(rec.as_uri()), load_log(rec))  # a directory is a local path: read in place
    with pytest.raises(FetchError, match="file:// URL names a file of this machine"):
        load_log("file://elsewhere/data/flight.bin")
    missing = (tmp_path / "missing.bin").as_uri()
    with pytest.raises(LogFormatError, match=rf"^{missing}: no such file"):
        load_log(missing)


def test_other_schemes_are_refused_by_name() -> None:
    with pytest.raises(FetchError, match=r"ftp:// is not read; give a path, or an http://, https:// or file://"):
        load_log("ftp://example.org/flight.bin")


def test_a_bad_log_by_url_is_named_by_its_url(server: Server) -> None:
    (server.root / "junk.bin").write_bytes(b"not a log at all")
    url = server.url("junk.bin")
    with pytest.raises(LogFormatError) as err:
        load_log(url)
    assert str(err.value).startswith(f"{url}: not a log hilnav can replay")
    assert str(cache_dir()) not in str(err.value)


def _evaluate(logs: list[str], json_path: Path, *extra: str) -> Any:
    args = ["evaluate", *logs, "--jobs", "2", "--mode", "tanh", "--windows", "70:95", "--no-progress",
            "--json", str(json_path), *extra]
    assert main(args) == 0
    return json.loads(json_path.read_text())


def test_evaluate_by_url_on_two_workers_is_the_evaluation_by_path(server: Server, tmp_path: Path) -> None:
    paths = [str(_served_recording(server, f"f{s}.hrec", s)) for s in (1, 2)]
    urls = [server.url(f"f{s}.hrec") for s in (1, 2)]
    _evaluate(paths, tmp_path / "paths.json")
    text = (tmp_path / "paths.json").read_text()
    by_url = _evaluate(urls, tmp_path / "urls.json")
    assert [lg["path"] for lg in by_url["logs"]] == urls
    for p, u in zip(paths, urls, strict=True):
        text = text.replace(json.dumps(p), json.dumps(u))
    assert without_wall(by_url) == without_wall(json.loads(text))
    assert sum(len(lg["windows"]) for lg in by_url["logs"]) == 2
    assert str(cache_dir()) not in (tmp_path / "urls.json").read_text()


def test_a_url_that_fails_is_that_units_failure(server: Server, tmp_path: Path,
                                                capsys: pytest.CaptureFixture[str]) -> None:
    _served_recording(server, "f1.hrec", 1)
    good, bad = server.url("f1.hrec"), server.url("gone.hrec")
    doc = _evaluate([bad, good], tmp_path / "out.json")
    assert [lg["path"] for lg in doc["logs"]] == [good]
    assert f"{bad}: FetchError: {bad}: HTTP 404" in capsys.readouterr().err


def test_a_corpus_log_by_url_is_the_log_by_path(server: Server) -> None:
    src = FLIGHTS / SMALLEST
    if not src.exists():
        pytest.skip("the flight corpus (../shared/data/flights) is not here")
    (server.root / SMALLEST).symlink_to(src)  # served from ../shared, not copied into the project
    _same(load_log(server.url(SMALLEST)), load_log(src))


def test_calibrate_reads_a_one_file_recording_by_url(server: Server, capsys: pytest.CaptureFixture[str]) -> None:
    rec = server.root.parent / "static"
    with Recorder(rec, fsync_interval_s=None, clock=lambda: 0.0) as r:
        for s in capture_sim_static(1.5, seed=9):
            r.write(s)
    (path,) = recording_files(rec)
    shutil.copyfile(path, server.root / "static.hrec")
    docs = []
    for source in (str(path), server.url("static.hrec")):
        assert main(["calibrate", "--recording", source, "--bootstrap", "3", "--seed", "2", "--json", "-"]) == 0
        docs.append(json.loads(capsys.readouterr().out))
    assert docs[1]["source"] == f"recording {server.url('static.hrec')}"
    assert {**docs[1], "source": None} == {**docs[0], "source": None}
    assert main(["calibrate", "--recording", server.url("gone.hrec")]) == 2
    assert f"{server.url('gone.hrec')}: HTTP 404" in capsys.readouterr().err


def test_evaluate_by_url_on_a_local_dask_cluster(server: Server, tmp_path: Path) -> None:
    """The workers of a LocalCluster fetch the logs themselves (they inherit the cache's environment)."""
    pytest.importorskip("distributed")
    paths = [str(_served_recording(server, f"f{s}.hrec", s)) for s in (1, 2)]
    urls = [server.url(f"f{s}.hrec") for s in (1, 2)]
    _evaluate(paths, tmp_path / "paths.json", "--jobs", "1")
    text = (tmp_path / "paths.json").read_text()
    for p, u in zip(paths, urls, strict=True):
        text = text.replace(json.dumps(p), json.dumps(u))
    by_url = _evaluate(urls, tmp_path / "urls.json", "--dask", "local")
    assert without_wall(by_url) == without_wall(json.loads(text))
    assert sorted(p for p, code in server.requests if code == 200) == ["/f1.hrec", "/f2.hrec"]


def test_replay_by_url(server: Server, tmp_path: Path) -> None:
    path = _served_recording(server, "flight.hrec", 1)
    url = server.url("flight.hrec")
    docs = []
    for source in (str(path), url):
        out = tmp_path / "replay.json"
        assert main(["replay", source, "--mode", "tanh", "--outage", "70:95", "--json", str(out)]) == 0
        docs.append(json.loads(out.read_text()))
    assert docs[1]["log"] == {**docs[0]["log"], "path": url}
    assert without_wall(docs[1]["modes"]) == without_wall(docs[0]["modes"])  # wall_s: the only clock key
    assert main(["replay", server.url("gone.hrec")]) == 2
