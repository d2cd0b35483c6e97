"""systemd's notification protocol (sd_notify(3)): READY=1, WATCHDOG=1, STATUS=..., STOPPING=1.

A datagram to the AF_UNIX socket named in $NOTIFY_SOCKET; a no-op when the service does not run under
systemd. Written out (a dozen lines) rather than a dependency: the protocol is one sendto().
"""

from __future__ import annotations

import os
import socket


class Notifier:
    def __init__(self, env: dict[str, str] | None = None) -> None:
        env = dict(os.environ) if env is None else env
        addr = env.get("NOTIFY_SOCKET", "")
        if addr.startswith("@"):  # abstract namespace
            addr = "\0" + addr[1:]
        self._addr = addr or None
        self._sock: socket.socket | None = None
        usec = env.get("WATCHDOG_USEC", "")
        pid = env.get("WATCHDOG_PID", "")
        ok_pid = not pid or pid == str(os.getpid())
        #: seconds between WATCHDOG=1 pets (half the unit's WatchdogSec), or None without a watchdog
        self.watchdog_interval_s = int(usec) / 2e6 if usec.isdigit() and int(usec) > 0 and ok_pid else None
        self.errors = 0

    @property
    def enabled(self) -> bool:
        return self._addr is not None

    def notify(self, *fields: str) -> None:
        if self._addr is None:
            return
        try:
            if self._sock is None:
                self._sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
            self._sock.sendto("\n".join(fields).encode(), self._addr)
        except OSError:
            self.errors += 1  # systemd gone or socket full: counted, never fatal

    def close(self) -> None:
        if self._sock is not None:
            self._sock.close()
            self._sock = None
