"""A node's process: init, the executor loop, SIGINT (the stop that loses nothing: final counts,
the acknowledgement wait, the recorder's drain), the DDS profile."""

from __future__ import annotations

import ctypes
import faulthandler
import os
import signal
import sys
import time
from typing import Callable

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from rclpy.qos import ReliabilityPolicy

from ..core.spec import ParamError

_SIGINT_COUNT = [0]          # SIGINTs received (a draining node stops at the second)


def _on_sigint(signum, frame):
    """SIGINT or SIGTERM: remember it, and raise nothing; the node's loop ends on
    :func:`running`, and its publishers wait for their subscribers before the context goes.
    Python's default KeyboardInterrupt would land inside whatever callback is running (in the
    rig, nearly always one): the executor logged it as a FATAL callback exception
    with a traceback, and raised during a message conversion it made spin_once fail with
    "RuntimeError: Unable to convert call argument", exit code 1."""
    _SIGINT_COUNT[0] += 1


def running() -> bool:
    """The condition of every node loop here: no SIGINT, context not shut down."""
    return not _SIGINT_COUNT[0] and rclpy.ok()


#: After SIGINT a draining node (the recorder) takes what its readers hold and what is still
#: coming: until it says it is settled (for the recorder: the writers it reads have left the
#: graph, or the plant's final counts are all received) and nothing new has come for
#: DRAIN_QUIET s; DRAIN_MAX s at most, or a second SIGINT.
DRAIN_QUIET = 0.25
DRAIN_MAX = 5.0


def _drain(executor, progress: Callable[[], tuple[int, bool]]) -> None:
    t0 = since = time.monotonic()
    last, _ = progress()
    while _SIGINT_COUNT[0] < 2 and rclpy.ok():
        executor.spin_once(timeout_sec=0.02)
        now, (count, settled) = time.monotonic(), progress()
        if count != last:
            last, since = count, now
        elif (settled and now - since > DRAIN_QUIET) or now - t0 > DRAIN_MAX:
            return


def use_dds_profile(env=None) -> None:
    """Point Fast DDS at the package's participant profile (config/dds/fastdds.xml: a 5 s lease,
    so a reader that died is dropped within 5 s instead of slowing its writers for 20 s) unless
    the user has chosen a profile file. Must run before the first participant is created."""
    env = os.environ if env is None else env
    if env.get('FASTRTPS_DEFAULT_PROFILES_FILE'):
        return
    from ..core.config import config_dir
    try:
        profile = config_dir() / 'dds' / 'fastdds.xml'
    except FileNotFoundError:
        return
    if profile.is_file():
        env['FASTRTPS_DEFAULT_PROFILES_FILE'] = str(profile)


def run_nodes(build: Callable[[], list], args=None, loop: Callable | None = None,
              drain: Callable[[list], tuple[int, bool]] | None = None,
              status: Callable[[], int] | None = None) -> int:
    """demo_nodes_py-style main for one or more nodes on one executor: init, build the nodes,
    run ``loop(nodes, executor)`` (default: spin until SIGINT or shutdown), clean up; exit 0 on
    SIGINT. A ParamError at construction (bad params file, unknown key, an output that cannot be
    written) or a malformed params file is reported on stderr with exit code 1, no traceback.

    With ``drain`` (the nodes' progress count, e.g. messages received, and whether they may stop)
    the executor goes on after SIGINT or SIGTERM taking what the subscriptions hold and what is
    still coming, until the nodes are settled and the count stops moving (see
    :data:`DRAIN_QUIET`); then the nodes are destroyed. A second SIGINT stops at once.
    ``status()`` is the exit code the caller will return (the rig's): the code the process ends
    with should rclpy's teardown hang (:func:`end_teardown_after`).

    The EventsExecutor has ~5x less overhead per callback than the default SingleThreadedExecutor,
    which is what bounds the lockstep rate. It is driven by spin_once: its spin() in Jazzy ignores
    SIGINT and starves timers.
    """
    signal.signal(signal.SIGINT, _on_sigint)
    signal.signal(signal.SIGTERM, _on_sigint)
    faulthandler.register(signal.SIGUSR1, all_threads=True)   # where a stop hangs (graph.py)
    use_dds_profile()
    try:
        # rclpy's handlers not installed: they would shut the context down at once, and with it
        # the publishers whose last messages are still unacknowledged (see wait_acknowledged)
        from rclpy.signals import SignalHandlerOptions
        rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    except RuntimeError as exc:     # rcl refuses a malformed params file or bad --ros-args
        print(f'[FATAL] {exc}', file=sys.stderr)
        return 1
    nodes: list = []
    executor = None
    code = 1             # until the nodes have stopped as asked (the status of a hung teardown)
    try:
        executor = EventsExecutor()
        nodes = build()
        for n in nodes:
            executor.add_node(n)
        if loop is not None:
            loop(nodes, executor)
        else:
            while running():
                executor.spin_once(timeout_sec=0.1)
        if drain is not None:
            _drain(executor, lambda: drain(nodes))
        code = 0
    except (KeyboardInterrupt, ExternalShutdownException):
        code = 0
    except ParamError as exc:
        print(f'[FATAL] {exc}', file=sys.stderr)
        return 1
    except RuntimeError:
        # rcl's RCLError from a callback that met the context SIGINT was shutting down (rclpy's
        # handler does that under a running callback): the stop asked for, not a failure
        if running():
            raise
        code = 0
    finally:
        for n in nodes:          # the final counts, after the last sample (the loop has ended)
            final = getattr(n, 'final_status', None)
            if final is not None and rclpy.ok():
                try:
                    final()
                except Exception:      # noqa: BLE001 - a report, never a reason to fail the stop
                    pass
        wait_acknowledged(nodes)
        if executor is not None:
            for n in nodes:
                # taken out of the executor first: a node the EventsExecutor still held was seen
                # to hang in destroy_node (rclpy waiting for its handle to be out of use)
                try:
                    executor.remove_node(n)
                except Exception:      # noqa: BLE001 - not in it, or it is gone: nothing to do
                    pass
            executor.shutdown()
        for n in nodes:
            finish = getattr(n, 'finish', None)   # its own end (the recorder closes its file,
            if finish is not None:                # the plant puts the valve at null)
                finish()
        # (cancelled once done: run_nodes also runs inside other processes, a test's, a caller's)
        cancel = end_teardown_after(DESTROY_WAIT, code or (status() if status is not None else 0))
        try:
            for n in nodes:
                n.destroy_node()
            rclpy.try_shutdown()
        finally:
            cancel()
    return 0


#: [s] how long the nodes' teardown in rclpy (destroy_node, the context's shutdown) may take,
#: once every node has finished its own end, before the process ends without it
DESTROY_WAIT = 5.0


def end_teardown_after(seconds: float, status: int = 0) -> Callable[[], None]:
    """In ``seconds`` [s] from now, unless the returned function was called first: every
    thread's stack to stderr ("Timeout (0:00:05)!"), then exit with ``status``. rclpy's
    destroy_node was seen to block inside the middleware holding the GIL, which stops every
    Python thread (a timed wait included), so neither timer is Python's: faulthandler's watchdog
    dumps the stacks and a POSIX timer run by libc calls ``_exit(status)``. Without
    timer_create, faulthandler's watchdog ends the process itself (status 1)."""
    sys.stdout.flush()                   # (_exit flushes nothing)
    sys.stderr.flush()
    try:
        delete = _exit_timer(seconds + 0.5, status)    # after the dump (well under 0.5 s)
    except (OSError, AttributeError):
        faulthandler.dump_traceback_later(seconds, exit=True)
        return faulthandler.cancel_dump_traceback_later
    faulthandler.dump_traceback_later(seconds, exit=False)

    def cancel() -> None:
        delete()
        faulthandler.cancel_dump_traceback_later()
    return cancel


class _SigEvent(ctypes.Structure):
    """Linux's struct sigevent with SIGEV_THREAD's members (64 bytes)."""
    _fields_ = [('value', ctypes.c_void_p), ('signo', ctypes.c_int), ('notify', ctypes.c_int),
                ('function', ctypes.c_void_p), ('attribute', ctypes.c_void_p),
                ('pad', ctypes.c_int * 8)]


class _TimeSpec(ctypes.Structure):
    _fields_ = [('sec', ctypes.c_long), ('nsec', ctypes.c_long)]


_SIGEV_THREAD, _CLOCK_MONOTONIC = 2, 1


def _exit_timer(seconds: float, status: int) -> Callable[[], None]:
    """A one-shot POSIX timer whose expiry libc handles on a thread of its own by calling
    ``_exit(status)`` (the sigval it passes): no Python code runs, so no GIL is needed. Returns
    the function that deletes it."""
    libc = ctypes.CDLL(None, use_errno=True)
    rt = libc if hasattr(libc, 'timer_create') else ctypes.CDLL('librt.so.1', use_errno=True)
    # (glibc >= 2.34 has timer_create in libc itself, older ones in librt)
    event = _SigEvent(value=status, notify=_SIGEV_THREAD,
                      function=ctypes.cast(libc._exit, ctypes.c_void_p))
    timer = ctypes.c_void_p()
    if rt.timer_create(_CLOCK_MONOTONIC, ctypes.byref(event), ctypes.byref(timer)) != 0:
        raise OSError(ctypes.get_errno(), 'timer_create')
    whole = int(seconds)
    spec = (_TimeSpec * 2)(_TimeSpec(0, 0), _TimeSpec(whole, int((seconds - whole) * 1e9)))
    if rt.timer_settime(timer, 0, spec, None) != 0:
        rt.timer_delete(timer)
        raise OSError(ctypes.get_errno(), 'timer_settime')
    return lambda: rt.timer_delete(timer)


#: [s] how long a stopping node waits, in all, for its subscribers to acknowledge what its
#: reliable publishers sent (a lagging recorder's backlog: 1000 samples at 2 kHz are 0.5 s)
ACK_WAIT = 2.0


def wait_acknowledged(nodes) -> None:
    """Before the nodes go: each reliable publisher waits (``ACK_WAIT`` s in all, a second
    SIGINT stops at once) until every subscriber has acknowledged its messages, so that a
    subscriber behind (the recorder) still gets what was published before the stop."""
    from rclpy.duration import Duration
    end = time.monotonic() + ACK_WAIT
    for n in nodes:
        for pub in list(getattr(n, 'publishers', ())):
            left = end - time.monotonic()
            if left <= 0.0 or _SIGINT_COUNT[0] >= 2 or not rclpy.ok():
                return
            if pub.qos_profile.reliability != ReliabilityPolicy.RELIABLE:
                continue
            try:
                pub.wait_for_all_acked(Duration(seconds=left))
            except Exception:      # noqa: BLE001 - a publisher already gone: nothing to wait for
                continue


#: [s] the longest a node's orderly stop takes by its own limits, from SIGINT to its exit: the
#: drain, the acknowledgement wait and rclpy's teardown (the loop's end, the final counts and the
#: closing of its files come on top: they have no limit of their own)
STOP_WAIT = DRAIN_MAX + ACK_WAIT + DESTROY_WAIT


def run_node(factory: Callable[[], Node], args=None) -> int:
    """:func:`run_nodes` for a single node."""
    return run_nodes(lambda: [factory()], args)
