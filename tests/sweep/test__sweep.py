"""The sweep's local cluster (``servo.app._sweep._client``): its workers' settings."""

from __future__ import annotations


def _worker_facts(dask_worker):
    import os

    import dask

    return {
        "profiler": "profile" in dask_worker.periodic_callbacks,
        "profile_enabled": dask.config.get("distributed.worker.profile.enabled"),
        "start_method": dask.config.get("distributed.worker.multiprocessing-method"),
        "malloc_trim": os.environ.get("MALLOC_TRIM_THRESHOLD_"),
        "omp_threads": os.environ.get("OMP_NUM_THREADS"),
    }


def test_local_workers_are_spawned_without_the_statistical_profiler(monkeypatch):
    """The profiler's hour of 1 s stack trees was what grew a worker's memory over a long sweep
    (docs/atlas.md); a spawned worker is what GL needs; dask's malloc trim threshold made every
    frame an mmap (a poster run 23 % slower), its one-thread BLAS stays."""
    from vservo.servo.app._sweep import _client

    monkeypatch.delenv("MALLOC_TRIM_THRESHOLD_", raising=False)  # the OS's value would win
    monkeypatch.delenv("OMP_NUM_THREADS", raising=False)

    client, cluster = _client(1, None)
    try:
        facts = list(client.run(_worker_facts).values())
    finally:
        client.close()
        cluster.close()
    assert facts == [
        {
            "profiler": False,
            "profile_enabled": False,
            "start_method": "spawn",
            "malloc_trim": None,
            "omp_threads": "1",
        }
    ]
