"""hilnav.telemetry.receive: the reply limiter (a token bucket per peer, bounded in peers). The receiver's
handling of each message is tested through the component (test_component, test_security, test_hardening)."""

from __future__ import annotations

from hilnav.telemetry.receive import REPLY_PEERS, ReplyLimiter


def test_a_peer_gets_its_burst_then_its_rate() -> None:
    lim = ReplyLimiter(rate_hz=10.0, burst=5.0)
    assert [lim.take("gcs", 0.0) for _ in range(6)] == [True] * 5 + [False]
    assert lim.take("gcs", 0.1) and not lim.take("gcs", 0.1)  # 10 a second: one more after 0.1 s
    assert not lim.take("gcs", 0.2, n=3) and lim.take("gcs", 0.5, n=3)  # a list costs n, all or nothing
    assert lim.take("gcs", 100.0, n=5) and not lim.take("gcs", 100.0)  # refilled to the burst, no further


def test_peers_have_buckets_of_their_own_and_the_oldest_is_forgotten() -> None:
    lim = ReplyLimiter(rate_hz=1.0, burst=1.0)
    assert lim.take("a", 0.0) and not lim.take("a", 0.0) and lim.take("b", 0.0)
    for k in range(REPLY_PEERS):  # a crowd of new peers pushes "a" out: it starts again with a full burst
        lim.take(("peer", k), 0.0)
    assert lim.take("a", 0.0)
