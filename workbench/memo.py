"""One kind of in-memory cache for values that threads share: bounded, least recently used out.

The app reads the diagnostics caches, the rays of a pixel grid and decoded frames from its
render thread, viser's callback threads and the point-cloud worker at once. A plain dict with
"if key not in cache: ...; return cache[key]" breaks there (another thread's eviction between
the test and the read is a KeyError; iterating while another thread inserts raises), and one
that is never emptied grows with every scene shown. :class:`BoundedCache` holds its entries
under one lock, drops the least recently used beyond `size`, and builds a missing value outside
the lock (a slow load does not stall the other threads; two threads may build the same value
once each, and the later one is kept).
"""

from __future__ import annotations

import threading
from collections import OrderedDict
from collections.abc import Callable, Hashable
from typing import Any

__all__ = ["BoundedCache"]


class BoundedCache:
    """A thread-safe mapping of at most `size` entries (least recently used dropped first)."""

    def __init__(self, size: int):
        if size < 1:
            raise ValueError(f"size must be at least 1, got {size}")
        self.size = size
        self._items: OrderedDict[Hashable, Any] = OrderedDict()
        self._lock = threading.Lock()

    def get(self, key: Hashable, default: Any = None) -> Any:
        with self._lock:
            if key not in self._items:
                return default
            self._items.move_to_end(key)
            return self._items[key]

    def put(self, key: Hashable, value: Any) -> Any:
        with self._lock:
            return self._put_locked(key, value)

    def _put_locked(self, key: Hashable, value: Any) -> Any:
        self._items[key] = value
        self._items.move_to_end(key)
        while len(self._items) > self.size:
            self._items.popitem(last=False)
        return value

    def get_or_make(self, key: Hashable, make: Callable[[], Any]) -> Any:
        """The value of `key`, made by `make()` (outside the lock) and kept if missing."""
        missing = object()
        value = self.get(key, missing)
        if value is missing:
            value = self.put(key, make())
        return value

    def setdefault(self, key: Hashable, value: Any) -> tuple[Any, bool]:
        """(the value of `key`, whether it was missing and `value` was put)."""
        with self._lock:
            if key in self._items:
                self._items.move_to_end(key)
                return self._items[key], False
            return self._put_locked(key, value), True

    def pop(self, key: Hashable, default: Any = None) -> Any:
        with self._lock:
            return self._items.pop(key, default)

    def clear(self) -> None:
        with self._lock:
            self._items.clear()

    def __contains__(self, key: Hashable) -> bool:
        with self._lock:
            return key in self._items

    def __len__(self) -> int:
        with self._lock:
            return len(self._items)
