"""Real processes for the integration tests: `millstab serve` and `millstab worker` started as
the user starts them, each in its own process group (so that a test can kill one machine's worth
of processes with SIGKILL), talking to the real Redis of the ``redis_url`` fixture."""

from __future__ import annotations

import pytest

from _cluster_kit import Cluster


@pytest.fixture
def cluster(tmp_path):
    made: list[Cluster] = []

    def make(broker: str | None = None, **settings) -> Cluster:
        c = Cluster(tmp_path, broker, **settings)
        made.append(c)
        return c

    yield make
    for c in made:
        c.stop()
