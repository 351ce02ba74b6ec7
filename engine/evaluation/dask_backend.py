"""The study's Dask backend (`engine.evaluation.study.run_study(scheduler=...)`); needs dask.distributed
(the optional extra ``dist``). Its own module so that the plugin class pickles by reference:
the workers must import smoothsynth (the same version) to run the study's tasks."""

from __future__ import annotations

import uuid

from distributed import Client, WorkerPlugin, as_completed

from engine.evaluation.samples import WORKER, compute_sample, init_worker, target_of


class GeneratorPlugin(WorkerPlugin):
    """Unpickles the study's generator once per Dask worker (also on workers that join later),
    with torch and numba on one thread (`engine.evaluation.samples.init_worker`)."""

    def __init__(self, gen_bytes: bytes, token: str):
        self.gen_bytes, self.token = gen_bytes, token
        self.name = f"smoothsynth-generator-{token}"

    def setup(self, worker):
        init_worker(self.gen_bytes)
        WORKER["token"] = self.token


def task(i, curve, params, token):
    """One sample on a Dask worker, with the generator its plugin loaded."""
    gen = WORKER.get("gen")
    if gen is None or WORKER.get("token") != token:
        raise RuntimeError("smoothsynth: this Dask worker has no generator (plugin not set up)")
    return compute_sample(i, curve, params, gen)


def execute(scheduler, todo, vs, params, gen_bytes, report) -> str:
    """Run the samples `todo` on the cluster at `scheduler` (an address or a Client), calling
    report(record) as each finishes; returns the scheduler's address."""
    own = not isinstance(scheduler, Client)
    client = Client(scheduler) if own else scheduler
    token = uuid.uuid4().hex[:12]
    plugin = GeneratorPlugin(gen_bytes, token)
    try:
        client.register_plugin(plugin)
        futures = [client.submit(task, i, target_of(vs, i), params, token,
                                 key=f"smoothsynth-{token}-{i}", pure=False) for i in todo]
        try:
            for f in as_completed(futures):
                report(f.result())
        except BaseException:
            client.cancel(futures)
            raise
        return client.scheduler.address
    finally:
        try:
            client.unregister_worker_plugin(plugin.name)
        except Exception:  # a closed connection or an old cluster: nothing left to clean up
            pass
        if own:
            client.close()
