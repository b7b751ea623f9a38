"""RateLimiter (token bucket) against a hand-driven clock."""

from __future__ import annotations

import pytest

from ur5_sim_bridge.ratelimit import RateLimiter


def test_burst_then_the_sustained_rate() -> None:
    t = [0.0]
    lim = RateLimiter(2.0, burst=3, clock=lambda: t[0])
    assert [lim.allow() for _ in range(5)] == [True, True, True, False, False]
    t[0] = 0.5  # one token back (2/s)
    assert [lim.allow() for _ in range(2)] == [True, False]
    t[0] = 100.0  # refills only up to the burst
    assert sum(lim.allow() for _ in range(10)) == 3
    assert lim.refused == 3 + 7


@pytest.mark.parametrize(("rate", "burst", "field"), [(0.0, 1, "rate"), (float("nan"), 1, "rate"), (1.0, 0, "burst")])
def test_bad_settings_name_the_field(rate: float, burst: int, field: str) -> None:
    with pytest.raises(ValueError, match=field):
        RateLimiter(rate, burst)
