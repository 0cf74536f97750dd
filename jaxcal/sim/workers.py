"""Scenario groups in worker processes (`run_suite(..., workers=N)`, `--workers N`).

A group is every job on one block design: they share one compiled solve, so a group stays in
one worker and pays for its compile once. Groups run in a bounded `ProcessPoolExecutor`
whose processes are started with `spawn`, so each has its own XLA runtime: XLA computations
are never started from several Python threads of one process (two concurrent executions can
deadlock XLA:CPU's intra-op thread pool), and a fork never copies a running XLA runtime.

Same numbers as the serial run: a spawned worker inherits this process's environment
(XLA_FLAGS, the BLAS thread counts), its initializer makes the settings the `jaxcal` program
makes (`enable_x64_and_cache`: x64, synchronous CPU dispatch, the shared persistent
compilation cache) and puts the default device on the same platform, and each job is the
same computation with the same seeds. XLA:CPU sizes its thread pool from the machine, so
every worker has the serial run's pool. XLA reads XLA_FLAGS once, when a backend starts: a
worker gets them as they are when it starts, so they must not change after this process's
backend started (`backend_started`). Results are put back in the serial order.

Ctrl-C: the terminal sends SIGINT to the workers too. They take the default action (the
kernel ends them at once, even inside a compile, and Python prints nothing), and this
process terminates whatever is left of the pool before its KeyboardInterrupt goes on.
Until a worker's initializer has run, it ignores SIGINT (it inherits SIG_IGN from the
moment it is started), so an early Ctrl-C cannot print a traceback from its imports.
"""

from __future__ import annotations

import contextlib
import os
import queue as queue_mod
import signal

_QUEUE = None  # in a worker: where its progress messages go (set by _init_worker)


def default_workers() -> int:
    """The number of cores: the default of --workers."""
    return os.cpu_count() or 1


def group_jobs(jobs) -> list[list[int]]:
    """Indices of `jobs` grouped by block design, in order of first appearance (the serial
    order: the jobs of one block run back to back)."""
    groups: dict = {}
    for k, job in enumerate(jobs):
        groups.setdefault(job[0].design, []).append(k)
    return list(groups.values())


def device_platform() -> str:
    """"cpu" or "gpu": where this process's default device is (what a worker then uses)."""
    import jax

    dev = jax.config.jax_default_device
    platform = dev.platform if dev is not None and not isinstance(dev, str) else jax.default_backend()
    return "cpu" if platform == "cpu" else "gpu"


def backend_started() -> bool:
    """Whether this process's XLA backend has started (and so has read XLA_FLAGS). A worker
    reads XLA_FLAGS as they are when it starts: flags changed after this process's backend
    started would make the workers compile otherwise than this process."""
    try:
        from jax._src import xla_bridge  # jax has no public query for this
    except ImportError:  # pragma: no cover
        return True
    check = getattr(xla_bridge, "backends_are_initialized", None)
    return True if check is None else bool(check())


def compiled_keys() -> set:
    """The compile-cache keys of the solver executables built in this process so far (what
    `jaxcal.ba.num_compiled` counts); they pickle, so workers' sets can be merged."""
    from ..runtime import executables

    return executables.built_keys(("stepped", "solve"))


def _init_worker(queue, platform: str) -> None:
    signal.signal(signal.SIGINT, signal.SIG_DFL)  # Ctrl-C ends a worker at once, silently
    global _QUEUE
    _QUEUE = queue
    from ..runtime.device import use_device
    from ..runtime.x64 import enable_x64_and_cache

    enable_x64_and_cache()
    use_device(platform)


def _run_group(run_scenario, ks, jobs) -> tuple[list, list]:
    """In a worker: run one group's jobs in order with `run_scenario` (`jaxcal.sim.dome`'s,
    passed by name); returns (results, the compile keys this group added). Progress goes to
    the parent through the queue."""
    before = compiled_keys()
    results = []
    for k, (sc, pc, mc, what) in zip(ks, jobs):
        _QUEUE.put(("start", k, f"  {sc.name}: {what or 'running'}"))
        results.append(run_scenario(sc, precal=pc, progress=lambda m: _QUEUE.put(("say", k, m)),
                                    monte_carlo=mc))
        _QUEUE.put(("done", k, sc.name))
    return results, list(compiled_keys() - before)


@contextlib.contextmanager
def _children_ignore_sigint():
    """Processes started inside inherit SIGINT ignored (see module); restored after."""
    try:
        old = signal.signal(signal.SIGINT, signal.SIG_IGN)
    except ValueError:  # not the main thread: signals are not ours to change
        yield
        return
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, old)


def _stop(pool, grace_s: float) -> None:
    """Shut `pool` down; processes still alive after `grace_s` are terminated."""
    # the pool keeps its processes in a private dict; there is no public way to end them
    procs = list((getattr(pool, "_processes", None) or {}).values())
    pool.shutdown(wait=False, cancel_futures=True)
    for p in procs:
        p.join(grace_s)
        if p.is_alive():
            p.terminate()
    for p in procs:
        p.join(1.0)
        if p.is_alive():
            p.kill()


def _release_semaphores(*queues) -> None:
    """Unlink the named semaphores of `queues` now (their finalizers, run once), for a process
    that may leave by os._exit (the `jaxcal` program after Ctrl-C): otherwise multiprocessing's
    resource tracker finds them at the exit and warns about leaked semaphores on stderr.
    multiprocessing has no public call for this; the queues and the pool are ours and dead."""
    from multiprocessing import synchronize, util

    locks = {id(v) for q in queues if q is not None for v in vars(q).values()
             if isinstance(v, synchronize.SemLock)}
    for fin in list(getattr(util, "_finalizer_registry", {}).values()):
        ref = getattr(fin, "_weakref", None)
        if ref is not None and id(ref()) in locks:
            fin()


def run_parallel(run_scenario, jobs, groups, say, workers: int) -> tuple[list, set]:
    """Run `groups` (lists of indices into `jobs`, each job `run_scenario`'s arguments: the
    scenario, pre-calibration, Monte Carlo flag and what to say) in up to `workers` spawned
    processes; returns (results in the order of `jobs`, the solver compile keys of all
    workers).

    Progress: a worker's own lines as they come, and "[k/n] name: done (m left)" in
    completion order. An exception in a worker (a ValueError of a scenario) is raised here.
    """
    import multiprocessing as mp
    from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait

    ctx = mp.get_context("spawn")
    q = ctx.Queue()
    n = len(jobs)
    order = sorted(groups, key=len, reverse=True)  # longest first: the pool ends sooner
    with _children_ignore_sigint():  # the pool starts its processes in submit
        pool = ProcessPoolExecutor(max_workers=min(workers, len(groups)), mp_context=ctx,
                                   initializer=_init_worker, initargs=(q, device_platform()))
        futures = {pool.submit(_run_group, run_scenario, ks, [jobs[k] for k in ks]): ks for ks in order}
    out, keys, finished = [None] * n, set(), 0

    def drain(block_s: float) -> None:
        nonlocal finished
        try:
            while True:
                kind, k, msg = q.get(timeout=block_s) if block_s else q.get_nowait()
                block_s = 0.0
                if kind == "done":
                    finished += 1
                    say(f"[{finished}/{n}] {msg}: done ({n - finished} left)")
                else:
                    say(msg)
        except queue_mod.Empty:
            pass

    try:
        pending = set(futures)
        while pending:
            drain(0.0)
            ready, pending = wait(pending, timeout=0.1, return_when=FIRST_COMPLETED)
            for f in ready:
                results, new = f.result()
                keys.update(new)
                for k, r in zip(futures[f], results):
                    out[k] = r
        while finished < n:  # the last messages travel on the queue, not with the results
            before = finished
            drain(1.0)
            if finished == before:
                break
    except BaseException:
        queues = (q, getattr(pool, "_call_queue", None), getattr(pool, "_result_queue", None))
        _stop(pool, grace_s=0.0)  # (shutdown forgets the pool's queues)
        _release_semaphores(*queues)
        raise
    _stop(pool, grace_s=5.0)
    return out, keys
