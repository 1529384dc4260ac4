"""Where the chunks run: worker processes on this machine, or a Dask cluster.

Both take the same tasks (chunk, its factor values, its seeds) and yield (chunk, rows) as
chunks finish, in any order; the caller writes each chunk's rows as it arrives, so an
interrupted sweep keeps every finished chunk. Neither engine lets a worker take work before it
has loaded the compiled code (`hil.campaigns.worker.warm_up`), and the caller has compiled
it once before any worker starts: workers only read numba's cache, never write it together.

- `local`: a `concurrent.futures.ProcessPoolExecutor` of spawned processes (`--jobs N`, default the core count).
  The campaign reaches each worker once, in its initializer; a task carries its chunk only.
  A worker warms up at its first task (an error there fails the sweep with its traceback: an
  initializer that raises would make the pool respawn workers for ever). Workers ignore
  SIGINT: Ctrl-C is the parent's, which terminates them. The sweep's reports (worst cases,
  plots) then run on the same workers (`local_workers`).
- `dask`: dask.distributed (`pip install -e '.[cluster]'`). With `--scheduler tcp://HOST:8786`
  a running cluster (`dask scheduler`, `dask worker tcp://HOST:8786` on the nodes, each with
  this package installed); without it a LocalCluster of `--jobs` single-threaded worker
  processes. The campaign is scattered to the workers once; at most `2 x workers` chunks are
  in flight (Dask's scheduler costs about 1 ms a task and slows with 100k+ queued tasks).
"""
from __future__ import annotations

import os
import signal
from collections.abc import Iterable, Iterator
from contextlib import contextmanager

from blocks.errors import InputError
from hil.campaigns.worker import TcuChoice, run_chunk, warm_up

ENGINES = ("local", "dask")
DASK_HINT = "pip install -e '.[cluster]' (or: pip install 'dask[distributed]')"


class EngineError(InputError):
    """An engine cannot be used as asked (missing package, unreachable scheduler): one line."""


def default_jobs() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:
        return os.cpu_count() or 1


# -- local -----------------------------------------------------------------------------------

_campaign = None
_tcu = None  # the TCU (worker.TcuChoice)
_warm = None  # (first, seed) until this worker has warmed up


def _init_local(campaign, first, seed, tcu) -> None:
    # nothing here may fail: multiprocessing replaces a worker whose initializer raises, for ever
    global _campaign, _tcu, _warm
    _ignore_sigint()
    _campaign = campaign
    _tcu = tcu
    _warm = (first, seed)


def _local_task(task):
    global _warm
    if _warm is not None:  # the worker's first task: load the compiled code before the chunk
        warm_up(_campaign, *_warm, *_tcu)
        _warm = None
    chunk, columns, seeds = task
    return chunk, run_chunk(_campaign, chunk, columns, seeds, *_tcu)


def _ignore_sigint() -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)


@contextmanager
def run_pool(jobs: int, initializer=_ignore_sigint, initargs: tuple = ()):
    """A pool of `jobs` spawned worker processes, which ignore SIGINT (`initializer` must too):
    Ctrl-C or an error in the body stops them at once instead of letting them finish work
    nobody will collect; a worker that dies (or cannot start: e.g. a script without the
    `if __name__ == "__main__":` guard that spawn needs) is an EngineError at once
    (BrokenProcessPool), where multiprocessing.Pool would wait for ever."""
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor
    from concurrent.futures.process import BrokenProcessPool

    pool = ProcessPoolExecutor(jobs, mp_context=mp.get_context("spawn"), initializer=initializer, initargs=initargs)
    try:
        yield pool
    except BaseException as e:
        for proc in list(getattr(pool, "_processes", {}).values()):
            proc.terminate()
        pool.shutdown(wait=True, cancel_futures=True)
        if isinstance(e, BrokenProcessPool):
            raise EngineError("a local worker process died (see its error above); "
                              "run amt-hil sweep from the command line, or guard a script's code with "
                              "if __name__ == '__main__':") from None
        raise
    pool.shutdown(wait=True)


@contextmanager
def local_workers(campaign, jobs: int, first: dict, seed, tcu: TcuChoice):
    """The local engine's pool (`run_pool`): `jobs` spawned workers that hold the campaign and
    warm up at their first chunk. A sweep runs its chunks and then its reports on it, so the
    reports start on workers that are up and have loaded the compiled code."""
    with run_pool(jobs, _init_local, (campaign, first, seed, tcu)) as pool:
        yield pool


def run_local(campaign, tasks: Iterable, jobs: int, first: dict, seed, tcu: TcuChoice, pool=None) -> Iterator:
    """Chunks on `jobs` spawned processes (`local_workers`, or `pool` if given: one of them),
    at most 2 x jobs in flight."""
    if pool is not None:
        yield from _feed(pool, tasks, jobs)
        return
    with local_workers(campaign, jobs, first, seed, tcu) as pool:
        yield from _feed(pool, tasks, jobs)


def _feed(pool, tasks: Iterable, jobs: int) -> Iterator:
    from concurrent.futures import FIRST_COMPLETED, wait

    pending = iter(tasks)
    running = {pool.submit(_local_task, t) for _, t in zip(range(2 * jobs), pending)}
    while running:
        done, running = wait(running, return_when=FIRST_COMPLETED)
        for f in done:
            yield f.result()
            nxt = next(pending, None)
            if nxt is not None:
                running.add(pool.submit(_local_task, nxt))


# -- dask ------------------------------------------------------------------------------------

def _dask_warm(campaign, first, seed, tcu) -> bool:
    warm_up(campaign, first, seed, *tcu)
    return True


def _dask_task(campaign, chunk, columns, seeds, tcu):
    return chunk, run_chunk(campaign, chunk, columns, seeds, *tcu)


def open_dask(jobs: int, scheduler: str | None):
    """(client, cluster or None): a client of the cluster at `scheduler`, or of a new LocalCluster."""
    try:
        from dask.distributed import Client, LocalCluster
    except ImportError:
        raise EngineError(f"--engine dask needs dask.distributed: {DASK_HINT}") from None
    if scheduler:
        try:
            return Client(scheduler, timeout=30), None
        except (OSError, TimeoutError) as e:
            raise EngineError(f"--scheduler {scheduler}: cannot connect ({' '.join(str(e).split())})") from None
    cluster = LocalCluster(n_workers=jobs, threads_per_worker=1, processes=True, dashboard_address=None,
                           silence_logs=40)  # logging.ERROR: the progress bar is the sweep's output
    return Client(cluster), cluster


def run_dask(campaign, tasks: Iterable, jobs: int, first: dict, seed, tcu: TcuChoice,
             scheduler: str | None = None) -> Iterator:
    from dask.distributed import as_completed

    tasks = list(tasks)
    if not tasks:
        return
    client, cluster = open_dask(jobs, scheduler)
    try:
        client.run(_dask_warm, campaign, first, seed, tcu)  # every worker, before any task
        workers = max(1, len(client.scheduler_info().get("workers", {})) or jobs)
        remote = client.scatter(campaign, broadcast=True)
        pending = iter(tasks)
        in_flight = [client.submit(_dask_task, remote, *t, tcu, pure=False)
                     for _, t in zip(range(2 * workers), pending)]
        done = as_completed(in_flight)
        for future in done:
            yield future.result()
            future.release()
            nxt = next(pending, None)
            if nxt is not None:
                done.add(client.submit(_dask_task, remote, *nxt, tcu, pure=False))
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


def check_engine(engine: str, scheduler: str | None) -> None:
    """Refuse, before anything runs, an engine that cannot be used as asked."""
    if engine not in ENGINES:
        raise EngineError(f"--engine {engine!r}: use {' or '.join(ENGINES)}")
    if engine == "local" and scheduler:
        raise EngineError("--scheduler needs --engine dask")
    if engine == "dask":
        try:
            import dask.distributed  # noqa: F401
        except ImportError:
            raise EngineError(f"--engine dask needs dask.distributed: {DASK_HINT}") from None


def run_engine(engine: str, campaign, tasks, jobs: int, first: dict, seed, scheduler: str | None = None,
               tcu: TcuChoice = TcuChoice(), pool=None) -> Iterator:
    """The chunks of `tasks` run by `engine`, as they come in, the TCU `tcu`; the local
    engine on `pool` (`local_workers`) if given."""
    check_engine(engine, scheduler)
    if engine == "local":
        return run_local(campaign, tasks, jobs, first, seed, tcu, pool)
    return run_dask(campaign, tasks, jobs, first, seed, tcu, scheduler)
