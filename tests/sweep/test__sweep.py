"""The sweep's local cluster (``servo.app._sweep._client``): its workers' settings."""

from __future__ import annotations


def _worker_facts(dask_worker):
    import dask

    return {
        "profiler": "profile" in dask_worker.periodic_callbacks,
        "profile_enabled": dask.config.get("distributed.worker.profile.enabled"),
        "start_method": dask.config.get("distributed.worker.multiprocessing-method"),
    }


def test_local_workers_are_spawned_without_the_statistical_profiler():
    """The profiler's hour of 1 s stack trees was what grew a worker's memory over a long sweep
    (docs/atlas.md); a spawned worker is what GL needs."""
    from vservo.servo.app._sweep import _client

    client, cluster = _client(1, None)
    try:
        facts = list(client.run(_worker_facts).values())
    finally:
        client.close()
        cluster.close()
    assert facts == [{"profiler": False, "profile_enabled": False, "start_method": "spawn"}]
