"""tests.netwait: a wait returns on the event, not after the timeout, and reports a timeout as False."""

from __future__ import annotations

import socket
import time

from tests.netwait import wait_readable


def test_wait_readable_returns_on_the_datagram_and_times_out_without_one() -> None:
    rx, tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM), socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        rx.bind(("127.0.0.1", 0))
        assert wait_readable([rx], 0.01) is False
        tx.sendto(b"x", rx.getsockname())
        t0 = time.monotonic()
        assert wait_readable([rx.fileno()], 30.0) is True
        assert time.monotonic() - t0 < 10.0  # it returned on the event, not at the 30 s timeout
    finally:
        rx.close()
        tx.close()
