"""A node's process: init, the executor loop, SIGINT (the stop that loses nothing: final counts,
the acknowledgement wait, the recorder's drain), the DDS profile."""

from __future__ import annotations

import faulthandler
import os
import signal
import sys
import threading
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
    :func:`running`, and its publishers wait for their subscribers before the context goes. Python's default KeyboardInterrupt would land inside whatever callback is
    running (in the rig, nearly always one): the executor logged it as a FATAL callback exception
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
              drain: Callable[[list], tuple[int, bool]] | None = None) -> int:
    """demo_nodes_py-style main for one or more nodes on one executor: init, build the nodes,
    run ``loop(nodes, executor)`` (default: spin until SIGINT or shutdown), clean up; exit 0 on
    SIGINT. A ParamError at construction (bad params file, unknown key, an output that cannot be
    written) or a malformed params file is reported on stderr with exit code 1, no traceback.

    With ``drain`` (the nodes' progress count, e.g. messages received, and whether they may stop)
    the executor goes on after SIGINT or SIGTERM taking what the subscriptions hold and what is
    still coming, until the nodes are settled and the count stops moving (see
    :data:`DRAIN_QUIET`); then the nodes are destroyed. A second SIGINT stops at once.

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
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except ParamError as exc:
        print(f'[FATAL] {exc}', file=sys.stderr)
        return 1
    except RuntimeError:
        # rcl's RCLError from a callback that met the context SIGINT was shutting down (rclpy's
        # handler does that under a running callback): the stop asked for, not a failure
        if running():
            raise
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
            finish = getattr(n, 'finish', None)   # its own end (the recorder closes its file)
            if finish is not None:
                finish()
            _destroy(n)
        rclpy.try_shutdown()
    return 0


#: [s] how long a node's destroy_node may take before the process goes on without it
DESTROY_WAIT = 5.0


def _destroy(node) -> None:
    """``node.destroy_node()``, given DESTROY_WAIT s: a destroy that hangs in rclpy is reported and
    left behind (the process exits without it) instead of holding the stop until a SIGKILL; an
    exception it raises is raised here."""
    done, failed = threading.Event(), []

    def destroy():
        try:
            node.destroy_node()
        except BaseException as exc:      # noqa: BLE001 - raised again in the caller
            failed.append(exc)
        finally:
            done.set()
    threading.Thread(target=destroy, name='destroy_node', daemon=True).start()
    if not done.wait(DESTROY_WAIT):
        print(f'[WARN] [{node.get_name()}]: destroy_node did not return within {DESTROY_WAIT:g} s '
              f'(rclpy); the process exits without it', file=sys.stderr)
    elif failed:
        raise failed[0]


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


def run_node(factory: Callable[[], Node], args=None) -> int:
    """:func:`run_nodes` for a single node."""
    return run_nodes(lambda: [factory()], args)
