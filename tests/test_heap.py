"""The flight's heap kept out of the cyclic collector's walks (gcs_bezier.service.heap)."""

from __future__ import annotations

import gc

from gcs_bezier.service.heap import frozen_heap


def test_frozen_heap_freezes_what_is_alive_and_gives_it_back() -> None:
    assert gc.get_freeze_count() == 0
    before = len(gc.get_objects())
    with frozen_heap():
        outer = gc.get_freeze_count()
        assert outer >= before
        built = [[i] for i in range(10_000)]  # tracked containers made during the flight
        with frozen_heap():
            assert gc.get_freeze_count() >= outer + len(built)
        assert gc.get_freeze_count() >= outer + len(built)  # the inner exit keeps it frozen
    assert gc.get_freeze_count() == 0


def test_frozen_heap_unfreezes_when_the_flight_raises() -> None:
    try:
        with frozen_heap():
            raise RuntimeError("link lost")
    except RuntimeError:
        pass
    assert gc.get_freeze_count() == 0
