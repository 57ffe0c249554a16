"""A child command run in its own process group, stopped whole when this process is told to stop.

The benchmark scripts (``benchmarks/bench_tests.py``, ``benchmarks/multiverse_full.py --command``)
run a long child (``make check``, ``python -m qcar_lib.multiverse`` with its Dask workers). Killed
with SIGTERM, they exited and left the child, and its workers under PID 1, running. Here the child
starts in a new session (so a terminal's Ctrl-C reaches only this process), and SIGINT, SIGTERM or
SIGHUP to this process stops the child's whole group: SIGINT to the child (so it stops its own
children and says what it kept), then SIGTERM, then SIGKILL to the group, each after a grace period; then :class:`Stopped` is raised, with the
exit status a shell reports (130 for SIGINT, 143 for SIGTERM, 129 for SIGHUP).
"""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import threading
import time

__all__ = ["Stopped", "run_in_group", "stop_group"]

#: the signals that stop the child's group
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)


class Stopped(KeyboardInterrupt):
    """This process was told to stop (``signum``); the child's group is stopped. ``status`` = 128 + signum."""

    def __init__(self, signum: int):
        super().__init__(signum)
        self.signum = int(signum)
        self.status = 128 + self.signum
        self.name = signal.Signals(self.signum).name


def _group_alive(pgid: int) -> bool:
    try:
        os.killpg(pgid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # a member this user cannot signal: still there
        return True
    return True


def stop_group(proc: subprocess.Popen, grace: float = 10.0) -> None:
    """Stop every process of ``proc``'s group: SIGINT to ``proc`` (as Ctrl-C, so that it stops its own children
    and says what it kept), then SIGTERM, then SIGKILL to the whole group, ``grace`` s apart.

    Parameters
    ----------
    proc : subprocess.Popen
        A child started as the leader of its own group (``start_new_session=True``).
    grace : float
        Seconds to wait after each signal for the group to end, s.

    Returns
    -------
    None
        When the group is gone (or after SIGKILL and a last wait).
    """
    pgid = proc.pid
    for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGKILL):
        if proc.poll() is not None and not _group_alive(pgid):
            return
        with contextlib.suppress(ProcessLookupError):
            if sig == signal.SIGINT and proc.poll() is None:  # the leader first, to stop its own children cleanly
                proc.send_signal(sig)
            else:
                os.killpg(pgid, sig)
        end = time.monotonic() + grace
        while time.monotonic() < end:
            with contextlib.suppress(subprocess.TimeoutExpired, ValueError, OSError):
                proc.communicate(timeout=0.1)  # drains its pipes, reaps the leader
            if proc.poll() is not None and not _group_alive(pgid):
                return
            time.sleep(0.05)


def _raise_stopped(signum, frame):
    raise Stopped(signum)


def run_in_group(cmd: list, grace: float = 10.0, **popen) -> subprocess.CompletedProcess:
    """Run ``cmd`` to its end in a new session; on SIGINT/SIGTERM/SIGHUP stop its group and raise :class:`Stopped`.

    Parameters
    ----------
    cmd : list of str
        The command.
    grace : float
        Seconds between the signals that stop the group (:func:`stop_group`), s.
    **popen
        Passed to :class:`subprocess.Popen` (``cwd``, ``stdout``, ``stderr``, ``text``, ...).

    Returns
    -------
    subprocess.CompletedProcess
        Its return code and, if piped, its output.

    Raises
    ------
    Stopped
        This process got SIGINT, SIGTERM or SIGHUP (or KeyboardInterrupt); the child's group is gone.
    """
    proc = subprocess.Popen(cmd, start_new_session=True, **popen)
    old = {}
    if threading.current_thread() is threading.main_thread():
        old = {s: signal.signal(s, _raise_stopped) for s in STOP_SIGNALS}
    try:
        try:
            out, err = proc.communicate()
        except KeyboardInterrupt as exc:  # Stopped, or a Ctrl-C before the handler was set
            for s in STOP_SIGNALS:  # a second signal while stopping does not cut the stop short
                if s in old:
                    signal.signal(s, signal.SIG_IGN)
            stop_group(proc, grace)
            raise Stopped(getattr(exc, "signum", signal.SIGINT)) from None
    finally:
        for s, h in old.items():
            signal.signal(s, h)
    return subprocess.CompletedProcess(cmd, proc.returncode, out, err)
