"""Execution backends: each runs `worker.run_point` on a list of jobs and calls `on_result`
with every record as soon as it finishes (in completion order).

local: a process pool on this machine (spawned processes: a forked MuJoCo/EGL state is not
       safe to share). ray: Ray tasks on a local instance (`address=None`, `workers` CPUs) or
       an existing cluster (`address="auto"` or "ray://host:10001"); each task asks for 1 CPU.
       The local instance listens on loopback only (`init_local_ray`); a cluster's network
       is its owner's.

`stop` (an event, `vsrl.experiments.runner.StopSignals`): once set, queued jobs are dropped;
local workers end their running episode at its next iteration (status "interrupted"), Ray
tasks are cancelled.
"""

from __future__ import annotations

import contextlib
import ipaddress
import multiprocessing as mp
import os
import threading
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait

from .worker import failed_record, init_local_worker, run_point

POLL_S = 0.5  # how often the parent looks at the stop event while episodes run


def make_stop_event():
    """An event the local pool's spawned workers can see (and the parent can set from a
    signal handler)."""
    return mp.get_context("spawn").Event()


def run_local(jobs: list[dict], on_result, workers: int, stop=None) -> None:
    if not jobs:
        return
    ctx = mp.get_context("spawn")
    stop = stop if stop is not None else ctx.Event()
    pool = ProcessPoolExecutor(max_workers=min(workers, len(jobs)), mp_context=ctx,
                               initializer=init_local_worker, initargs=(stop,))
    abort = False
    try:
        pending = {pool.submit(run_point, job): job for job in jobs}
        while pending:
            done, _ = wait(pending, timeout=POLL_S, return_when=FIRST_COMPLETED)
            if stop.is_set():  # drop what has not started; running ones return soon
                for fut in [f for f in pending if f.cancel()]:
                    pending.pop(fut)
            for fut in done:
                job = pending.pop(fut, None)
                if job is None or fut.cancelled():
                    continue
                try:
                    record = fut.result()
                except Exception as exc:  # noqa: BLE001 - e.g. a worker killed by the OS
                    if stop.is_set():  # killed by the same signal: not an episode error
                        continue
                    record = failed_record(job, "worker failed", exc)
                on_result(record)
    except KeyboardInterrupt:  # a second signal: do not wait for the running episodes
        stop.set()
        abort = True
        raise
    finally:
        pool.shutdown(wait=not abort, cancel_futures=True)


# Ray's switch for "this node is alone on the machine", read when `ray` is imported. Ray turns it
# on by itself on macOS and Windows; with it, the node's address is the loopback address.
_RAY_SINGLE_NODE_ENV = {"RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER": "0",
                        # No usage report leaves the machine (release wheels already send none).
                        "RAY_USAGE_STATS_ENABLED": "0"}


@contextlib.contextmanager
def _ray_single_node():
    """While Ray starts: its single-node switch on, in this process and in the environment
    the GCS server, raylet and agents inherit (the workers inherit the raylet's). Both are
    restored afterwards, so a later `ray.init(address=...)` to a cluster in the same process is
    not affected."""
    from ray._private import ray_constants

    saved_env = {key: os.environ.get(key) for key in _RAY_SINGLE_NODE_ENV}
    saved_flag = ray_constants.ENABLE_RAY_CLUSTER
    os.environ.update(_RAY_SINGLE_NODE_ENV)
    # Read at import, and `ray` may be imported already (vsrl.sweep checks that it is there).
    ray_constants.ENABLE_RAY_CLUSTER = False
    try:
        yield
    finally:
        ray_constants.ENABLE_RAY_CLUSTER = saved_flag
        for key, value in saved_env.items():
            if value is None:
                os.environ.pop(key, None)
            else:
                os.environ[key] = value


def init_local_ray(workers: int, runtime_env: dict | None = None) -> str:
    """Start a new local Ray instance with `workers` CPUs whose every process listens on
    127.0.0.1 only, and connect this process to it. Returns the node's address.

    Why: `ray.init()` on Linux takes the machine's external address as the node address and
    then serves on every interface. `_node_ip_address="127.0.0.1"` alone does not help: Ray
    replaces a loopback address by the external one unless its single-node switch
    (`RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER=0`, the default on macOS/Windows) is on. With the node
    address at 127.0.0.1 Ray's own rule binds the GCS server, the raylet's node and object
    managers, every worker's gRPC server, the runtime-env agent, and (with `ray[default]`) the
    dashboard agent and the metrics exporter to loopback.

    Measured here (Ray 2.61.0, Linux, `ss -tlnp` / psutil, one task run), listening sockets:
    - plain `ray.init(num_cpus=1, include_dashboard=False)`: the driver, gcs_server, the raylet
      (2 ports) and the worker on `*` (0.0.0.0 and ::), the runtime-env agent on the external
      address; the same with `_node_ip_address="127.0.0.1"`;
    - through this function: all six on 127.0.0.1 (gRPC's dual-stack socket shows it as
      ::ffff:127.0.0.1); no UDP socket either way. tests/test_ray_loopback.py checks it.

    `address="local"`: always a new instance, never one that `ray start` or RAY_ADDRESS points
    at (that one is a cluster, bound however its owner chose)."""
    import ray

    kwargs = {"address": "local", "num_cpus": workers, "include_dashboard": False,
              "log_to_driver": False, "_node_ip_address": "127.0.0.1"}
    if runtime_env is not None:
        kwargs["runtime_env"] = runtime_env
    with _ray_single_node():
        ray.init(**kwargs)
    node_ip = ray.util.get_node_ip_address()
    if not ipaddress.ip_address(node_ip).is_loopback:  # a Ray that no longer honours the switch
        ray.shutdown()
        raise RuntimeError(f"the local Ray instance took the node address {node_ip}, not "
                           "loopback; refusing to run on it (see vsrl.experiments.backends)")
    return node_ip


def run_ray(jobs: list[dict], on_result, workers: int, address: str | None = None,
            working_dir: str | None = None, stop=None) -> None:
    """Ray backend. `working_dir` ships a code folder to a remote cluster (runtime_env);
    on a local instance the workers import vsrl from this environment."""
    import ray

    if not jobs:
        return
    stop = stop if stop is not None else threading.Event()
    # MUJOCO_GL is chosen by vsrl.sim when the worker imports it.
    runtime_env = {"env_vars": {"OMP_NUM_THREADS": "1"}}
    if working_dir:
        runtime_env["working_dir"] = working_dir
        runtime_env["excludes"] = [".venv", "logs", ".git", "*.rrd"]
    started_here = not ray.is_initialized()
    if started_here and address is None:
        init_local_ray(workers, runtime_env)
    elif started_here:
        ray.init(address=address, runtime_env=runtime_env, log_to_driver=False)
    remote = ray.remote(num_cpus=1, max_retries=0)(run_point)
    try:
        refs = {remote.remote(job): job for job in jobs}
        while refs and not stop.is_set():
            ready, _ = ray.wait(list(refs), num_returns=1, timeout=POLL_S)
            for ref in ready:
                job = refs.pop(ref)
                try:
                    record = ray.get(ref)
                except Exception as exc:  # noqa: BLE001 - a task or its worker died
                    record = failed_record(job, "ray task failed", exc)
                on_result(record)
    finally:
        for ref in refs:
            ray.cancel(ref, force=True)
        if started_here:
            ray.shutdown()
