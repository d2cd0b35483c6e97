"""What the MAVLink component keeps across restarts: the signing timestamp and ODOMETRY's reset_counter.

Both must only grow. The signing timestamp because a peer refuses a stream whose timestamp went back
(and because, on a board without a real-time clock, the wall clock reads 1970 at boot: a key's past
packets would be accepted again, mavlink.md §1 "Signing"); the reset counter because an autopilot
tells a re-zeroed height (every restart: z is relative to the first navigating altitude) from a jump
only by the counter changing.

One small JSON file, ``mavlink-state.json`` in the state directory (systemd ``StateDirectory=hilnav``
gives ``$STATE_DIRECTORY``), written atomically (temporary file, fsync, rename, fsync of the directory) with
mode 0600. A file
that cannot be read or parsed is reported once and replaced: the service runs on without it.
"""

from __future__ import annotations

import json
import logging
import os
from dataclasses import dataclass

log = logging.getLogger("hilnav.telemetry")

STATE_FILE = "mavlink-state.json"
#: the signing timestamp is written at least this often (and at exit): after a crash at most this much
#: of timestamp may be handed out again, which is why the start adds it (see SigningState.start)
SAVE_INTERVAL_S = 30.0


def state_dir_from(configured: str) -> str:
    """The directory of ``[mavlink] state_dir``: as configured, else systemd's $STATE_DIRECTORY, else ""."""
    if configured:
        return configured
    return os.environ.get("STATE_DIRECTORY", "").split(":")[0]


@dataclass
class PersistentState:
    """The kept values; :meth:`load` and :meth:`save` never raise (problems are logged and counted)."""

    directory: str
    signing_timestamp: int = 0
    reset_counter: int = 0
    save_errors: int = 0

    @property
    def path(self) -> str:
        return os.path.join(self.directory, STATE_FILE) if self.directory else ""

    @classmethod
    def load(cls, directory: str) -> PersistentState:
        state = cls(directory)
        if not directory:
            return state
        try:
            with open(state.path, encoding="utf-8") as fh:
                data = json.load(fh)
            ts, rc = data.get("signing_timestamp", 0), data.get("reset_counter", 0)
            if not (isinstance(ts, int) and isinstance(rc, int) and 0 <= ts < 2**48 and rc >= 0):
                raise ValueError(f"values out of range: {data!r}")
            state.signing_timestamp, state.reset_counter = ts, rc
        except FileNotFoundError:
            pass  # first start
        except (OSError, ValueError, AttributeError) as exc:
            log.warning("MAVLink state %s cannot be used (%s); starting afresh", state.path, exc)
        return state

    def save(self) -> bool:
        """Write the file atomically; False (logged once) when it cannot be written."""
        if not self.directory:
            return False
        tmp = self.path + ".tmp"
        data = {"signing_timestamp": int(self.signing_timestamp), "reset_counter": int(self.reset_counter)}
        try:
            os.makedirs(self.directory, mode=0o750, exist_ok=True)
            fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
            with os.fdopen(fd, "w", encoding="utf-8") as fh:
                json.dump(data, fh)
                fh.flush()
                os.fsync(fh.fileno())
            os.replace(tmp, self.path)
            # the rename is durable only once the directory is: a power cut could otherwise bring the old
            # file back, whose timestamp a recorded command is newer than (component.make_durable)
            dfd = os.open(self.directory, os.O_RDONLY)
            try:
                os.fsync(dfd)
            finally:
                os.close(dfd)
        except OSError as exc:
            self.save_errors += 1
            if self.save_errors == 1:
                log.error("MAVLink state cannot be written to %s (%s); counted in state_save_errors", self.path, exc)
            return False
        return True
