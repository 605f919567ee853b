"""Prometheus metrics of the service (``GET /metrics``, names prefixed ``millstab_``).

Jobs run in other processes than the API (embedded worker processes, or ``millstab worker`` on
other machines), and several API replicas may share one job store. So the job metrics are not
counted in the API process: they are computed from the job store at each scrape
(:meth:`worker.store.Store.snapshot`), and every replica reports the same numbers. They cover
the jobs the store keeps (finished jobs until ``MILLSTAB_RESULT_TTL_DAYS``); when old jobs are
purged the histogram and retry counts fall, which Prometheus treats as a counter reset. Only the
request latency is counted in the API process itself (per replica).
"""

from __future__ import annotations

from prometheus_client import CollectorRegistry, Histogram
from prometheus_client.core import CounterMetricFamily, GaugeMetricFamily, HistogramMetricFamily

#: upper bounds of the job and chunk duration buckets [s]
DURATION_BUCKETS_S = (0.1, 0.5, 1.0, 2.0, 5.0, 10.0, 30.0, 60.0, 300.0, 900.0, 3600.0, 14400.0)
#: upper bounds of the request latency buckets [s]
REQUEST_BUCKETS_S = (0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1.0, 2.5, 5.0, 10.0, 30.0)


def _histogram(name: str, doc: str, labels: list[str], samples: dict[tuple, list[float]]) -> HistogramMetricFamily:
    family = HistogramMetricFamily(name, doc, labels=labels)
    for key, values in sorted(samples.items()):
        buckets, total = [], 0.0
        for bound in DURATION_BUCKETS_S:
            buckets.append((repr(bound), sum(1 for v in values if v <= bound)))
        buckets.append(("+Inf", len(values)))
        total = float(sum(values))
        family.add_metric(list(key), buckets, total)
    return family


class StoreCollector:
    """Job, chunk and worker metrics read from the job store at scrape time.

    Parameters
    ----------
    store : Store or RedisStore
        The job store.
    live_after_s : float
        A worker whose last heartbeat is older than this is not counted as live [s].
    """

    def __init__(self, store, live_after_s: float):
        self.store = store
        self.live_after_s = float(live_after_s)

    def describe(self):
        return []  # collected at scrape time only

    def collect(self):
        from worker.store import STATES

        snap = self.store.snapshot()
        jobs = GaugeMetricFamily("millstab_jobs", "Jobs in the store by kind and state.", labels=["kind", "state"])
        kinds = sorted({k for k, _ in snap.jobs})
        for kind in kinds:
            for state in STATES:
                jobs.add_metric([kind, state], snap.jobs.get((kind, state), 0))
        yield jobs
        yield GaugeMetricFamily("millstab_queue_depth", "Chunks waiting for a worker.", value=snap.queued_units)
        yield GaugeMetricFamily("millstab_chunks_running", "Chunks being run by a worker.", value=snap.running_units)
        by_job: dict[tuple, list[float]] = {}
        for kind, outcome, seconds in snap.job_durations_s:
            by_job.setdefault((kind, outcome), []).append(seconds)
        yield _histogram("millstab_job_duration_seconds", "Time from a job's start to its end, by kind and "
                         "final state.", ["kind", "state"], by_job)
        by_chunk: dict[tuple, list[float]] = {}
        for kind, seconds in snap.chunk_durations_s:
            by_chunk.setdefault((kind,), []).append(seconds)
        yield _histogram("millstab_chunk_duration_seconds", "Time from a chunk's first start to its result, "
                         "by kind.", ["kind"], by_chunk)
        retries = CounterMetricFamily("millstab_chunk_retries", "Chunk starts beyond the first (a worker died "
                                      "or lost its lease), by kind.", labels=["kind"])
        for kind in kinds:
            retries.add_metric([kind], snap.retries.get(kind, 0))
        yield retries
        live = GaugeMetricFamily("millstab_workers_live", f"Workers whose last heartbeat is at most "
                                 f"{self.live_after_s:g} s old.")
        ages = GaugeMetricFamily("millstab_worker_heartbeat_age_seconds", "Seconds since each known worker's "
                                 "last heartbeat.", labels=["worker"])
        n = 0
        for worker, last in sorted(snap.workers.items()):
            age = max(0.0, snap.now - float(last))
            n += age <= self.live_after_s
            ages.add_metric([worker], age)
        live.add_metric([], n)
        yield live
        yield ages


class Metrics:
    """The registry of one application: request latency, and the store's job metrics."""

    def __init__(self, store, live_after_s: float):
        self.registry = CollectorRegistry(auto_describe=False)
        self.requests = Histogram("millstab_http_request_duration_seconds",
                                  "Latency of the API's responses by method, route template and status.",
                                  ["method", "route", "status"], buckets=REQUEST_BUCKETS_S, registry=self.registry)
        self.registry.register(StoreCollector(store, live_after_s))

    def observe_request(self, method: str, route: str, status: int, seconds: float) -> None:
        self.requests.labels(method, route, str(status)).observe(seconds)

    def render(self) -> bytes:
        from prometheus_client import generate_latest

        return generate_latest(self.registry)
