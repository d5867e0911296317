"""The contract checker itself: a publication too slow for its declared rate fails, a fast enough one passes."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest

from graspling.checks import check_pub
from graspling.shared import keys
from graspling.shared import messages as m
from graspling.shared.bus import Bus, BusConfig
from tests.conftest import free_port

pytestmark = pytest.mark.timeout(60)


def _publish(bus: Bus, rate_hz: float, stop: threading.Event) -> None:
    publisher = bus.publisher(keys.WORLD_STATE)
    seq = 0
    while not stop.wait(1.0 / rate_hz):
        seq += 1
        publisher.put(
            m.WorldState(
                stamp=time.time(),
                seq=seq,
                scene_seq=1,
                names=["table"],
                positions=np.zeros((1, 3)),
                orientations=np.array([[0.0, 0.0, 0.0, 1.0]]),
            )
        )


@pytest.mark.parametrize(("rate_hz", "passes"), [(8.0, False), (45.0, True)])
def test_a_publication_is_held_to_its_declared_rate(rate_hz: float, passes: bool) -> None:
    bus = Bus.open(BusConfig(mode="peer", connect=[], listen=[f"tcp/127.0.0.1:{free_port()}"]))
    stop = threading.Event()
    thread = threading.Thread(target=_publish, args=(bus, rate_hz, stop), daemon=True)
    thread.start()
    try:
        results = {r.check: r for r in check_pub(bus, keys.WORLD_STATE, seconds=1.5, rate_tolerance=0.6)}
    finally:
        stop.set()
        thread.join(5.0)
        bus.close()
    assert results["valid samples"].passed
    assert results["rate"].passed is passes, results["rate"].detail
