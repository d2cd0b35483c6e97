"""A log named by a URL, brought to a local file the importers can read (docs/cluster.md).

``http://`` and ``https://`` logs are streamed (standard library only: urllib.request) into a cache
directory, one file per URL (named by a hash of the URL), and read from there; ``file://`` URLs are
local paths and are read in place. A worker of a parallel run calls this itself, so every worker
needs to reach the URL, not only the machine the command was typed on.

* **Atomic.** The body is written to a ``.part`` file of this process and renamed onto the cache
  file only once it is whole (as many bytes as ``Content-Length`` says, when the server says it), so
  two workers fetching the same URL at once never read a half file: each renames a whole copy, and the
  last rename wins.
* **Revalidated, not trusted.** A cached copy is reused only when the server answers ``304 Not
  Modified`` to a conditional request built from the ``ETag`` / ``Last-Modified`` it sent with the
  copy (RFC 9110 §13.1), and only with the copy they came with (the same inode); a server that sends
  neither is downloaded again each time.
* **Bounded waits.** ``HILNAV_URL_TIMEOUT_S`` (default :data:`DEFAULT_TIMEOUT_S`, within
  [:data:`MIN_TIMEOUT_S`, :data:`MAX_TIMEOUT_S`]) is the longest the server may stay silent: when
  connecting and between two reads of the body.

Every failure is a :class:`FetchError` (an OSError) naming the URL and what to do.
"""

from __future__ import annotations

import contextlib
import hashlib
import http.client
import json
import os
import re
import tempfile
import urllib.error
import urllib.parse
import urllib.request
from pathlib import Path
from typing import Any

#: the environment variable that sets the timeout (it reaches local workers; a cluster's workers need
#: it in their own environment)
TIMEOUT_ENV = "HILNAV_URL_TIMEOUT_S"
DEFAULT_TIMEOUT_S = 60.0
MIN_TIMEOUT_S = 0.05
MAX_TIMEOUT_S = 3600.0
#: the schemes read; anything else of the form ``scheme://`` is refused by name
SCHEMES = ("http", "https", "file")
#: bytes per read of the body (one socket read at most waits the timeout)
CHUNK_BYTES = 1 << 20
_SCHEME_RE = re.compile(r"^([A-Za-z][A-Za-z0-9+.-]*)://")
_SUFFIX_RE = re.compile(r"^\.[A-Za-z0-9]{1,8}$")


#: what the commands' help says of a LOG argument
SOURCE_HELP = ("a path, or an http://, https:// or file:// URL the workers can reach (fetched into a cache; a "
               "recording directory only by path, a one-file .hrec either way: docs/cluster.md)")


class FetchError(OSError):
    """A URL that could not be brought here; the message names it and what to do."""


def url_scheme(source: str | os.PathLike[str]) -> str | None:
    """The lower-case scheme when ``source`` is written as a URL (``scheme://...``), else None (a path)."""
    if not isinstance(source, str):
        return None
    m = _SCHEME_RE.match(source)
    return m.group(1).lower() if m else None


def is_url(source: str | os.PathLike[str]) -> bool:
    return url_scheme(source) is not None


def url_suffix(url: str) -> str:
    """The extension of the URL's path (``.bin``, ``.ulg``, ``.hrec``...), lower-case; "" when none."""
    suffix = Path(urllib.parse.unquote(urllib.parse.urlsplit(url).path)).suffix.lower()
    return suffix if _SUFFIX_RE.match(suffix) else ""


def configured_timeout_s() -> float:
    """The timeout from HILNAV_URL_TIMEOUT_S, or the default; ValueError outside its range."""
    text = os.environ.get(TIMEOUT_ENV, "").strip()
    if not text:
        return DEFAULT_TIMEOUT_S
    try:
        value = float(text)
    except ValueError:
        value = float("nan")
    if not MIN_TIMEOUT_S <= value <= MAX_TIMEOUT_S:  # NaN fails too
        raise ValueError(f"{TIMEOUT_ENV}={text!r}: expected seconds within [{MIN_TIMEOUT_S}, {MAX_TIMEOUT_S}], e.g. 60")
    return value


def cache_dir() -> Path:
    """Where fetched logs are kept: ``$XDG_CACHE_HOME/hilnav/logs`` (default ``~/.cache``), or under
    the temporary directory when there is no home to put it in."""
    base = os.environ.get("XDG_CACHE_HOME", "").strip()
    if base:
        return Path(base) / "hilnav" / "logs"
    try:
        return Path.home() / ".cache" / "hilnav" / "logs"
    except RuntimeError:  # no HOME and no passwd entry
        return Path(tempfile.gettempdir()) / f"hilnav-{os.getuid()}" / "logs"


def local_path(source: str | os.PathLike[str], timeout_s: float | None = None,
               directory: Path | None = None) -> Path:
    """The local file or directory to read for ``source``: a path as it is, a ``file://`` URL's path,
    an ``http(s)://`` URL's cached copy (fetched or revalidated now)."""
    scheme = url_scheme(source)
    if scheme is None:
        return Path(source)
    url = str(source)
    if scheme not in SCHEMES:
        raise FetchError(f"{url}: {scheme}:// is not read; give a path, or an http://, https:// or file:// URL")
    if scheme == "file":
        parts = urllib.parse.urlsplit(url)
        if parts.netloc not in ("", "localhost"):
            raise FetchError(f"{url}: a file:// URL names a file of this machine (file:///path); "
                             f"mount {parts.netloc}'s files or serve them over http://")
        return Path(urllib.request.url2pathname(parts.path))
    return fetch(url, configured_timeout_s() if timeout_s is None else timeout_s, directory or cache_dir())


def _key(url: str) -> str:
    return hashlib.sha256(url.encode("utf-8")).hexdigest()[:40]


def _read_meta(meta_path: Path, data_path: Path, url: str) -> dict[str, Any]:
    """The validators stored with the cached copy, when they describe the copy that is there."""
    try:
        meta = json.loads(meta_path.read_text(encoding="utf-8"))
        st = data_path.stat()
    except (OSError, ValueError):
        return {}
    # the inode ties the validators to the very copy they came with: a copy another worker renamed
    # over it since (perhaps of a newer version) has another, and is then fetched again, not trusted
    if (not isinstance(meta, dict) or meta.get("url") != url or meta.get("bytes") != st.st_size
            or meta.get("inode") != st.st_ino):
        return {}
    return meta


def _part_file(path: Path) -> tuple[Any, Path]:
    """A new ``.part`` file beside ``path``, of this call alone (two workers, or two threads, never share one)."""
    fd, name = tempfile.mkstemp(dir=path.parent, prefix=f"{path.name}.", suffix=".part")
    return os.fdopen(fd, "wb"), Path(name)


def _replace_atomically(path: Path, data: bytes) -> None:
    fh, part = _part_file(path)
    with fh:
        fh.write(data)
    os.replace(part, path)


REACHABLE = "the URL must be reachable from every worker (docs/cluster.md)"


def _open(url: str, headers: dict[str, str], timeout_s: float) -> Any:
    """The response to a GET of ``url``, or None for 304 Not Modified; FetchError for the rest."""
    host = urllib.parse.urlsplit(url).netloc
    request = urllib.request.Request(url, headers={"User-Agent": "hilnav", **headers})
    try:
        return urllib.request.urlopen(request, timeout=timeout_s)  # the schemes are checked in local_path
    except urllib.error.HTTPError as exc:
        exc.close()
        if exc.code == 304:
            return None
        hint = "check the URL" if exc.code in (401, 403, 404, 410) else "the server refused it; try again later"
        raise FetchError(f"{url}: HTTP {exc.code} {exc.reason}: {hint}; {REACHABLE}") from None
    except (urllib.error.URLError, TimeoutError) as exc:  # urlopen wraps a timeout to connect, not one to answer
        reason = exc.reason if isinstance(exc, urllib.error.URLError) else exc
        if isinstance(reason, TimeoutError):
            raise FetchError(f"{url}: no answer from {host} within {timeout_s:g} s; check the server, or "
                             f"raise {TIMEOUT_ENV}") from None
        raise FetchError(f"{url}: cannot reach {host}: {reason}; {REACHABLE}") from None
    except (OSError, http.client.HTTPException) as exc:  # a reset or a malformed answer
        raise FetchError(f"{url}: the connection to {host} failed ({type(exc).__name__}: {exc}); "
                         f"try again; {REACHABLE}") from None


def fetch(url: str, timeout_s: float, directory: Path) -> Path:
    """``url``'s body as a file of ``directory`` (see the module docstring); FetchError when it cannot be."""
    parts = urllib.parse.urlsplit(url)
    if parts.path.endswith("/"):
        raise FetchError(f"{url}: a directory cannot be read from a URL (a hilnav recording directory "
                         "neither): give the URL of one file (.bin, .log, .ulg or a single .hrec), or give "
                         "the directory's path on a filesystem every worker mounts")
    key = _key(url)
    data_path = directory / f"{key}{url_suffix(url)}"
    meta_path = directory / f"{key}.json"
    try:
        directory.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise FetchError(f"{url}: cannot create the log cache {directory}: {exc.strerror}; set "
                         "XDG_CACHE_HOME to a writable directory") from None
    meta = _read_meta(meta_path, data_path, url)
    headers = {}
    if meta.get("etag"):
        headers["If-None-Match"] = str(meta["etag"])
    if meta.get("last_modified"):
        headers["If-Modified-Since"] = str(meta["last_modified"])
    response = _open(url, headers, timeout_s)
    if response is None:  # 304: the cached copy is the server's
        if data_path.exists():
            return data_path
        response = _open(url, {}, timeout_s)  # deleted meanwhile (the cache was cleared): fetch it whole
        if response is None:
            raise FetchError(f"{url}: the server answered 304 Not Modified to an unconditional request; "
                             "check the server")
    with response:
        kind = response.headers.get_content_type()
        if kind == "text/html":
            raise FetchError(f"{url}: the server sent an HTML page, not a log (a directory listing, a login "
                             "page?); a hilnav recording directory cannot be read from a URL: give the URL of "
                             "one file (.bin, .log, .ulg or a single .hrec)")
        length_text = response.headers.get("Content-Length")
        expected = int(length_text) if length_text and length_text.strip().isdigit() else None
        try:
            out, part = _part_file(data_path)
        except OSError as exc:
            raise FetchError(f"{url}: cannot write the log cache {directory}: {exc.strerror}; set "
                             "XDG_CACHE_HOME to a writable directory") from None
        received = 0
        try:
            with out as fh:
                while chunk := response.read(CHUNK_BYTES):
                    fh.write(chunk)
                    received += len(chunk)
                fh.flush()
                os.fsync(fh.fileno())
                inode = os.fstat(fh.fileno()).st_ino
        except TimeoutError:
            part.unlink(missing_ok=True)
            raise FetchError(f"{url}: the server stopped sending for {timeout_s:g} s after {received} bytes; "
                             f"try again, or raise {TIMEOUT_ENV}") from None
        except http.client.HTTPException as exc:  # e.g. IncompleteRead of a chunked body
            part.unlink(missing_ok=True)
            raise FetchError(f"{url}: the download broke after {received} bytes ({type(exc).__name__}); "
                             "try again") from None
        except OSError as exc:  # a reset connection, or the cache's disk full
            part.unlink(missing_ok=True)
            raise FetchError(f"{url}: the download broke after {received} bytes ({type(exc).__name__}: {exc}); "
                             f"try again (the log cache is {directory})") from None
        if expected is not None and received != expected:
            part.unlink(missing_ok=True)
            raise FetchError(f"{url}: the download stopped after {received} of {expected} bytes (Content-Length): "
                             "the server or the network cut it; try again")
        os.replace(part, data_path)
        new_meta = {"url": url, "bytes": received, "inode": inode, "etag": response.headers.get("ETag"),
                    "last_modified": response.headers.get("Last-Modified")}
    # the copy is whole and read now; without its validators it is only fetched again next time
    with contextlib.suppress(OSError):
        _replace_atomically(meta_path, json.dumps(new_meta).encode("utf-8"))
    return data_path


__all__ = [
    "DEFAULT_TIMEOUT_S",
    "SOURCE_HELP",
    "TIMEOUT_ENV",
    "FetchError",
    "cache_dir",
    "configured_timeout_s",
    "fetch",
    "is_url",
    "local_path",
    "url_scheme",
    "url_suffix",
]
