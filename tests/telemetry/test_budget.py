"""hilnav.telemetry.budget: the two input pools of a link, per poll and as token buckets on the clock."""

from __future__ import annotations

from hilnav.telemetry.budget import MAX_MESSAGES_PER_POLL, RESERVED, SHARED, InputBudget, Pool


def takes(budget: InputBudget, link: str, trusted: bool, now_s: float, n: int) -> int:
    return sum(budget.take(link, trusted, now_s) for _ in range(n))


def test_a_poll_parses_at_most_the_per_poll_counts() -> None:
    b = InputBudget()
    b.begin_poll("udpin:a", 0.0)
    assert takes(b, "udpin:a", False, 0.0, 1000) == SHARED.per_poll
    assert takes(b, "udpin:a", True, 0.0, 1000) == RESERVED.per_poll  # the shared pool is spent: reserved only
    b.begin_poll("udpin:a", 0.0)
    assert takes(b, "udpin:a", True, 0.0, 1000) == MAX_MESSAGES_PER_POLL  # reserved first, then shared


def test_a_flood_of_untrusted_senders_cannot_spend_the_reserved_pool() -> None:
    b = InputBudget()
    for k in range(50):
        b.begin_poll("udpin:a", k * 0.01)
        takes(b, "udpin:a", False, k * 0.01, 500)
        assert takes(b, "udpin:a", True, k * 0.01, 3) == 3  # the ground station's requests still parse


def test_the_rate_refills_with_time_up_to_the_burst() -> None:
    b = InputBudget(reserved=Pool(per_poll=100, rate_hz=10.0, burst=5.0), shared=Pool(0, 0.0, 0.0))
    b.begin_poll("serial", 0.0)
    assert takes(b, "serial", True, 0.0, 100) == 5  # the burst
    b.begin_poll("serial", 0.2)
    assert takes(b, "serial", True, 0.2, 100) == 2  # 10 a second for 0.2 s
    b.begin_poll("serial", 100.0)
    assert takes(b, "serial", True, 100.0, 100) == 5  # refilled, never beyond the burst
    assert takes(b, "serial", False, 100.0, 10) == 0  # untrusted: the shared pool is empty


def test_links_have_pools_of_their_own() -> None:
    b = InputBudget()
    b.begin_poll("udpin:a", 0.0)
    takes(b, "udpin:a", False, 0.0, 1000)
    b.begin_poll("serial:/dev/ttyS0", 0.0)
    assert takes(b, "serial:/dev/ttyS0", False, 0.0, 1000) == SHARED.per_poll
