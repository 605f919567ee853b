"""Job kinds that misbehave on purpose, for the fault tests of the service.

``crash`` kills its own worker process (a poison job); ``spin`` runs without ever reporting
progress or heeding an exception raised into it (a runaway kernel). Workers run them only with ``MILLSTAB_TEST_KINDS=true``
(:func:`enable`); no API route submits them, so users cannot reach them.
"""

from __future__ import annotations

import os
import signal
import time


class AnyRequest:
    """Accepts any JSON object as the request."""

    @staticmethod
    def model_validate(data):
        return data


def crash(request: dict, progress=None):
    """Kill this process with SIGKILL, as a segfaulting kernel or the out-of-memory killer does."""
    if progress is not None:
        progress(0.0)
    os.kill(os.getpid(), signal.SIGKILL)
    time.sleep(60)  # not reached


def spin(request: dict, progress=None):
    """Never return and never call ``progress``, not even when an exception is raised into it (a
    soft time limit): a compiled kernel that never gives control back behaves so. Only killing
    its process stops it. (It sleeps in short steps, to spare the CPU.)"""
    while True:
        try:
            time.sleep(0.05)
        except Exception:  # noqa: BLE001 - a runaway kernel does not hear the soft limit
            continue


def enable() -> None:
    """Add the ``crash`` and ``spin`` kinds to :data:`worker.kinds.KINDS` of this process."""
    from .kinds import KINDS, JobKind

    for name in ("crash", "spin"):
        KINDS.setdefault(f"test_{name}", JobKind(request_model="worker.testkinds:AnyRequest",
                                                 solver=f"worker.testkinds:{name}", public=False))
