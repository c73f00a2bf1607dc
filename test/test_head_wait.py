"""HeadWait: a measurement waits for the head's feedback to reach its stamp, in order,
for ``wait_s`` at most."""

from __future__ import annotations

import time
from collections import Counter
from typing import Any

from gap_tracking import wire
from gap_tracking.nodes.common.head import HeadFeed, HeadWait
from gap_tracking.units import MM

MS = 1_000_000


class _Counts:
    """What HeadFeed needs of a node's diagnostics: decoding and counting."""

    def __init__(self) -> None:
        self.counts: Counter[str] = Counter()

    def read(self, decode: Any, raw: bytes, work: bool = True) -> Any:
        return decode(raw)

    def count(self, name: str) -> None:
        self.counts[name] += 1


def _setup(wait_s: float) -> tuple[HeadFeed, HeadWait, list[int]]:
    feed = HeadFeed(_Counts())  # type: ignore[arg-type]
    handled: list[int] = []
    return feed, HeadWait(feed, lambda raw: handled.append(wire.stamp_of(raw)), wait_s), handled


def _head(feed: HeadFeed, stamp_ns: int, mm: float = 0.0) -> None:
    feed.take(wire.point_stamped(stamp_ns, "base_link", mm * MM))


def _measurement(stamp_ns: int) -> bytes:
    return wire.point_stamped(stamp_ns, "gap_seam", 0.0)


def test_a_measurement_the_feedback_has_reached_is_handled_at_once() -> None:
    feed, waits, handled = _setup(1.0)
    waits.offer(_measurement(5 * MS))  # no feedback yet: nothing to wait for
    _head(feed, 10 * MS)
    waits.offer(_measurement(10 * MS))
    assert handled == [5 * MS, 10 * MS] and feed.diag.counts["head_waits"] == 0


def test_measurements_ahead_of_the_feedback_wait_for_it_in_order() -> None:
    feed, waits, handled = _setup(1.0)
    _head(feed, 10 * MS)
    waits.offer(_measurement(11 * MS))
    waits.offer(_measurement(12 * MS))
    assert handled == []
    _head(feed, 11 * MS)
    waits.release()
    assert handled == [11 * MS]  # the next one still waits for its own stamp
    _head(feed, 13 * MS)
    waits.offer(_measurement(13 * MS))  # reached, but behind one that waits: after it
    assert handled == [11 * MS, 12 * MS, 13 * MS]
    assert feed.diag.counts["head_waits"] == 3  # 13 ms queued behind 12 ms


def test_no_measurement_waits_longer_than_wait_s() -> None:
    feed, waits, handled = _setup(0.02)
    _head(feed, 10 * MS)
    waits.offer(_measurement(20 * MS))
    waits.release()
    assert handled == []
    time.sleep(0.03)  # the wait itself: 20 ms
    waits.release()
    assert handled == [20 * MS]


def test_no_wait_hands_every_measurement_over_at_once() -> None:
    feed, waits, handled = _setup(0.0)
    _head(feed, 10 * MS)
    waits.offer(_measurement(20 * MS))
    waits.clear()
    assert handled == [20 * MS]


def test_clear_forgets_the_waiting_ones() -> None:
    feed, waits, handled = _setup(1.0)
    _head(feed, 10 * MS)
    waits.offer(_measurement(20 * MS))
    waits.clear()
    _head(feed, 30 * MS)
    waits.release()
    assert handled == []


def test_exposures_a_node_never_took_are_counted_by_the_stamps() -> None:
    from gap_tracking.nodes.common.frame_age import ExposureCount
    seen = ExposureCount(MS)
    took = [seen.take(k * MS) for k in (10, 11, 14, 15, 15, 3, 5)]
    assert took == [0, 0, 2, 0, 0, 0, 1]  # a repeat and a restart count no gap
    assert seen.missed == 3 and seen.span == len(took) + seen.missed
