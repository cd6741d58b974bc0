"""Token buckets per client address, for the endpoints a script could hammer: creating
players and joining games. Each address may spend ``per_minute`` at once and gets them back
at that steady rate; a refused caller is told how long to wait (HTTP 429, ``Retry-After``).

In memory and per server process: with several servers behind a load balancer each one
limits on its own, which bounds what one address costs any one of them.
"""

from __future__ import annotations

import math
import threading
import time

from starlette.requests import HTTPConnection


class TokenBuckets:
    """:param per_minute: burst size and refill rate (tokens per minute) of every address."""

    MAX_ADDRESSES = 100_000
    """Addresses tracked before the full (refilled, so forgettable) buckets are dropped."""

    def __init__(self, per_minute: int, clock=time.monotonic) -> None:
        self.capacity = float(per_minute)
        self.rate = per_minute / 60.0
        self._clock = clock
        self._buckets: dict[str, tuple[float, float]] = {}
        self._lock = threading.Lock()

    def take(self, address: str) -> float:
        """Spend one token of ``address``: 0.0 when granted, else the seconds until one is
        back."""
        with self._lock:
            now = self._clock()
            tokens, stamp = self._buckets.get(address, (self.capacity, now))
            tokens = min(self.capacity, tokens + (now - stamp) * self.rate)
            granted = tokens >= 1.0
            self._buckets[address] = (tokens - 1.0 if granted else tokens, now)
            if len(self._buckets) > self.MAX_ADDRESSES:
                self._forget_full(now)
            return 0.0 if granted else (1.0 - tokens) / self.rate

    def _forget_full(self, now: float) -> None:
        refill_s = self.capacity / self.rate
        self._buckets = {a: b for a, b in self._buckets.items() if now - b[1] < refill_s}


def retry_after(wait_s: float) -> str:
    """The ``Retry-After`` header value (whole seconds, at least 1)."""
    return str(max(1, math.ceil(wait_s)))


def client_address(connection: HTTPConnection) -> str:
    """The caller's address as uvicorn saw it (behind a proxy: the forwarded one, when
    uvicorn trusts that proxy, see ``--forwarded-allow-ips``)."""
    return connection.client.host if connection.client else "unknown"
