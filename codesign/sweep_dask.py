"""The dask.distributed side of :mod:`codesign.sweep`: a cluster or an external scheduler, the points as tasks.

Imported only by a sweep that runs on dask (``--workers`` above 1, or ``--scheduler``): the
in-process sweep of ``--workers 1`` never loads dask.
"""

from __future__ import annotations

import contextlib
import logging
import os
import re
from collections.abc import Callable, Sequence

from .sweep import CONNECT_TIMEOUT, DaskMissing, SchedulerError

__all__ = ["check_dask", "run_on_dask"]


def check_dask() -> None:
    """Raise :class:`codesign.sweep.DaskMissing` unless dask.distributed imports."""
    try:
        import dask.distributed  # noqa: F401
    except ImportError:
        raise DaskMissing("codesign sweep runs on dask.distributed: pip install 'codesign[distributed]'") from None


_SCHEME = re.compile(r"^(tcp|tls|inproc|ucx|ws|wss)://\S+$")


def _connect(address: str):
    """A Client of an external scheduler, or SchedulerError within a few seconds."""
    from dask.distributed import Client

    if not _SCHEME.match(address) and not re.match(r"^[A-Za-z0-9.\-\[\]:]+:\d+$", address):
        raise SchedulerError(f"expected a scheduler address like tcp://host:8786, got '{address}'")
    try:
        with _quiet_dask():
            return Client(address, timeout=CONNECT_TIMEOUT)
    except (OSError, TimeoutError, ValueError) as exc:
        raise SchedulerError(f"no dask scheduler answered at '{address}' within {CONNECT_TIMEOUT:g} s "
                             f"({exc.__class__.__name__})") from None
    except Exception as exc:  # noqa: BLE001 - something answered, but not a scheduler's handshake
        raise SchedulerError(f"what answers at '{address}' is not a dask scheduler "
                             f"({exc.__class__.__name__} in the handshake)") from None


@contextlib.contextmanager
def _quiet_dask():
    """dask.distributed's own log lines off (a sweep reports in its own words)."""
    logger = logging.getLogger("distributed")
    level = logger.level
    logger.setLevel(logging.CRITICAL)
    try:
        yield
    finally:
        logger.setLevel(level)


@contextlib.contextmanager
def _stderr_to_devnull():
    """The worker processes started here inherit /dev/null as stderr: a Ctrl-C, which the terminal
    sends to them too, must not print their tracebacks over the one line of ours."""
    import sys

    with contextlib.suppress(Exception):
        sys.stderr.flush()
    try:
        saved = os.dup(2)
    except OSError:
        yield
        return
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, 2)
        yield
    finally:
        os.dup2(saved, 2)
        os.close(saved)
        os.close(devnull)


def _close_quietly(client, cluster) -> None:
    logging.getLogger("distributed").setLevel(logging.CRITICAL)
    with contextlib.suppress(BaseException):
        client.close(timeout=5)
    if cluster is not None:
        with contextlib.suppress(BaseException), _stderr_to_devnull():
            cluster.close(timeout=5)


def run_on_dask(fn: Callable, jobs: Sequence[tuple[int, tuple]], record: Callable[[int, dict], None],
                failed: Callable[[int, BaseException], dict], workers: int | None = None,
                scheduler: str | None = None) -> None:
    """``fn(*args)`` of every ``(k, args)`` in ``jobs`` as a dask task; ``record(k, row)`` as each finishes.

    Parameters
    ----------
    fn : callable
        Returns a point's row (:func:`codesign.sweep.solve_point`).
    jobs : sequence of (int, tuple)
        The point's number and the arguments of ``fn``.
    record : callable
        Called in this process with each point's number and row, in the order they finish.
    failed : callable
        The row of a point whose task raised (a worker lost, say), from its number and the exception.
    workers : int, optional
        Worker processes of a LocalCluster (default 2), when no ``scheduler``.
    scheduler : str, optional
        Address of an existing scheduler; SchedulerError when it does not answer.
    """
    from dask.distributed import Client, LocalCluster, as_completed

    cluster = None
    if scheduler:
        client = _connect(scheduler)
    else:
        with _quiet_dask(), _stderr_to_devnull():
            cluster = LocalCluster(n_workers=workers or 2, threads_per_worker=1, processes=True,
                                   dashboard_address=None, silence_logs=logging.CRITICAL)
            client = Client(cluster)
    try:
        futures = {client.submit(fn, *args, pure=False): k for k, args in jobs}
        for future in as_completed(futures):
            k = futures[future]
            try:
                row = future.result()
            except Exception as exc:  # noqa: BLE001 - a worker lost or a point's own error
                row = failed(k, exc)
            record(k, row)
    finally:
        _close_quietly(client, cluster)
