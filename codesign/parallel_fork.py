"""A multi-start's independent runs shared with forked children (issue 17).

Threads do not pay off for IPOPT under CasADi's Python binding (casadi 3.8.2, Ipopt 3.14.19): a
solve on a second thread takes the GIL several times per IPOPT iteration, and Ipopt itself lets
one MUMPS factorisation run at a time, so two threads solving the completed plant's nine starts
took 3.1–3.3 s of wall and 5.1–5.4 s of CPU where one took 3.4–4.0 s of both (an idle machine).
Processes share neither: :func:`run_forked` forks children that solve starts beside the parent.

The runs are handed out one at a time through a pipe of run numbers, so a slow start does not
hold up the others: each process (the parent too, in its main thread, where Ctrl-C reaches IPOPT
as before) reads the next number, solves that run on its copy of the NLP (the same built solver,
copied by the fork, so the same iterates to the bit) and, when the pipe is empty, the children send
their runs back.  A run a child did not return (it died) is solved again in the parent, in order.  With
``first_decides`` the parent solves the first run itself, beside the children's, and where that run
says the others are not wanted (the first leximin stage's GP start failed) ends them unread.
Before its first claim the parent does the work :func:`codesign.parallel.meanwhile` left for it.
The children take SIGINT's default action (they end at once); the parent, interrupted, kills them
before it raises.
"""

from __future__ import annotations

import contextlib
import copyreg
import io
import os
import pickle
import select
import signal
from types import MappingProxyType

from .parallel import run_meanwhile

__all__ = ["dumps", "end_child", "read_pickled", "run_forked"]

#: Seconds the parent waits for a child's answers after its own runs before solving the
#: missing runs itself (a child that hangs must not hang the command).
_PATIENCE = 300.0

#: Run numbers are sent as two bytes; more runs than this go in turn.
_MAX_RUNS = 2048


def run_forked(nlp, calls, workers: int, first_decides=None) -> list[tuple] | None:
    """The runs ``calls`` (``(args, kwargs)`` of :meth:`codesign.nlp.CoDesignNLP.run`) shared by
    this process and ``workers − 1`` forked children.

    ``first_decides`` (see :func:`codesign.parallel.run_all`): the first run is solved here while the
    children take the others; where ``first_decides(run)`` is False (or it raised) the children are
    ended unread and the first run alone is returned.

    Returns
    -------
    list of (run, lam_x, solves), in the order of ``calls``, or None when nothing was forked
    (too many runs); a run that raised raises here, the first in order.  Nothing is recorded
    on ``nlp``: the caller folds the counters in.
    """
    if len(calls) > _MAX_RUNS:
        return None
    first = 1 if first_decides is not None else 0  # run 0 is this process's own, outside the pipe
    claims_r, claims_w = os.pipe()
    os.write(claims_w, b"".join(i.to_bytes(2, "little") for i in range(first, len(calls))))
    os.close(claims_w)  # the pipe ends once every number is read
    children: dict[int, int] = {}  # pid -> the read end of its answers
    parent = os.getpid()
    wanted = len(calls)
    try:
        for _ in range(workers - 1):
            answers_r, answers_w = os.pipe()
            pid = os.fork()
            if pid == 0:  # the child: never returns
                os.close(answers_r)
                _child(nlp, calls, claims_r, answers_w, parent)
            os.close(answers_w)
            children[pid] = answers_r
        got = {}
        if first:
            i, *item = _run(nlp, calls, 0)
            got[0] = item
            if item[3] is not None or not first_decides(item[0]):
                wanted = 1  # the others are not asked for: the children are ended below, unread
        if wanted > 1:
            run_meanwhile()  # the command's work it would do later anyway, while the children take the first runs
            got.update((i, item) for i, *item in _claim(nlp, calls, claims_r))
            for pid, fd in list(children.items()):
                for i, *item in _answers(fd):
                    got[i] = item
                os.close(fd)
                del children[pid]
                end_child(pid)
    finally:
        os.close(claims_r)
        for pid, fd in children.items():  # interrupted, or an error, or not wanted: the children end now
            os.close(fd)
            end_child(pid)
    done = []
    for i, (args, kwargs) in enumerate(calls[:wanted]):
        if i not in got:  # its child died: solved here
            before = nlp.solves
            out = nlp.run(*args, **kwargs)
            got[i] = (out, nlp.last_lam_x, nlp.solves - before, None)
            nlp.solves = before
        out, lam_x, solves, exc = got[i]
        if exc is not None:
            raise exc
        done.append((out, lam_x, solves))
    return done


def _run(nlp, calls, i):
    """Run ``i`` solved here: ``(i, run, lam_x, solves, exception)``, nothing recorded on ``nlp``."""
    args, kwargs = calls[i]
    before = nlp.solves
    try:
        run = nlp.run(*args, **kwargs)
    except Exception as exc:  # noqa: BLE001 - raised by the parent, in the runs' order
        return i, None, None, 0, exc
    finally:
        solves, nlp.solves = nlp.solves - before, before
    return i, run, nlp.last_lam_x, solves, None


def _claim(nlp, calls, claims_r):
    """Solve runs by the numbers read from the pipe until it is empty: ``(i, run, lam_x, solves,
    exception)`` each; after a run that raised, none more (as in turn)."""
    out = []
    while True:
        raw = os.read(claims_r, 2)
        if len(raw) < 2:
            return out
        out.append(_run(nlp, calls, int.from_bytes(raw, "little")))
        if out[-1][4] is not None:
            return out


def _child(nlp, calls, claims_r, answers_w, parent) -> None:
    """A forked child's whole life: SIGINT ends it, its runs go back pickled, then ``os._exit``
    (no exit handlers, no flushing of the parent's buffers)."""
    code = 1
    try:
        from .pareto_ends import die_with_parent

        die_with_parent(parent)
        signal.signal(signal.SIGINT, signal.SIG_DFL)
        done = _claim(nlp, calls, claims_r)
        try:
            data = pickle.dumps(done)
        except Exception:  # noqa: BLE001 - an exception that does not pickle: said in words
            done = [(i, run, lam, n, exc if exc is None else RuntimeError(repr(exc))) for i, run, lam, n, exc in done]
            data = pickle.dumps(done)
        with os.fdopen(answers_w, "wb") as stream:
            stream.write(data)
        code = 0
    finally:
        os._exit(code)


def _answers(fd) -> list:
    """A child's pickled runs, or none when it died or did not answer in time."""
    return read_pickled(fd, _PATIENCE)


def read_pickled(fd, patience: float) -> list:
    """What a forked child wrote to ``fd`` before closing it, unpickled; an empty list when it died,
    sent half (killed part-way) or stayed silent for ``patience`` seconds.  The callers then do its
    share themselves."""
    chunks, waited = [], 0.0
    while True:
        ready, _, _ = select.select([fd], [], [], 1.0)
        if not ready:
            waited += 1.0
            if waited >= patience:
                return []
            continue
        chunk = os.read(fd, 1 << 16)
        if not chunk:
            break
        chunks.append(chunk)
    try:
        return pickle.loads(b"".join(chunks))
    except Exception:  # noqa: BLE001 - a child killed half-way: its share is done by the caller
        return []


def end_child(pid: int) -> None:
    """Kill a child (it has answered, or it will not: no waiting for a hung one) and reap it."""
    with contextlib.suppress(OSError):
        os.kill(pid, signal.SIGKILL)
    with contextlib.suppress(ChildProcessError):
        os.waitpid(pid, 0)


def _proxy(items: dict) -> MappingProxyType:
    return MappingProxyType(items)


class _Pickler(pickle.Pickler):
    """The standard pickler, which also takes the read-only mappings (``MappingProxyType``) codesign's
    results hold: as their contents, made read-only again on loading (plain :func:`pickle.loads`)."""

    dispatch_table = {**copyreg.dispatch_table, MappingProxyType: lambda m: (_proxy, (dict(m),))}


def dumps(obj) -> bytes:
    """``obj`` pickled for a forked child's pipe, read-only mappings included (see :class:`_Pickler`)."""
    buf = io.BytesIO()
    _Pickler(buf, protocol=pickle.HIGHEST_PROTOCOL).dump(obj)
    return buf.getvalue()
