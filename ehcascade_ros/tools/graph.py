"""Run the node graph as separate processes from the installed executables, and watch it.

Used by ``make demo`` and the node tests. The executables are found the way ``ros2 run`` finds them
(ament index: ``<prefix>/share/ament_index/resource_index/packages/ehcascade_ros``, then
``<prefix>/lib/ehcascade_ros/<name>``) in the environment of a colcon workspace's ``setup.bash``.

DDS stays on this machine: every process gets ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` and a
private ``ROS_DOMAIN_ID`` before it starts. Children are started in their own session and stopped by
SIGINT to their process group.
"""

from __future__ import annotations

import math
import os
import signal
import subprocess
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..core.topics import NODES_CASCADE, NODES_PIDF  # (the registry's rosters)

PACKAGE = 'ehcascade_ros'


def private_dds_env(env: dict, domain_id: int | None = None) -> dict:
    """A copy of env with DDS kept on loopback in a private domain; the ROS-wheel bootstrap
    variables cleared so a child re-derives its library path from its own venv."""
    env = dict(env)
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    if domain_id is not None:
        env['ROS_DOMAIN_ID'] = str(domain_id)
    env.setdefault('ROS_DOMAIN_ID', str(100 + os.getpid() % 100))
    env.pop('_ROS_WHEELS_BOOTSTRAP_COMPLETE', None)
    env.pop('LD_LIBRARY_PATH', None)
    env['PYTHONUNBUFFERED'] = '1'
    from ..nodes.common import use_dds_profile   # this process's collector, and every child
    use_dds_profile(env)
    return env


def workspace_env(install_dir: str | os.PathLike, base: dict | None = None) -> dict:
    """The environment after ``source <install_dir>/setup.bash`` (run by bash, as a user would)."""
    setup = Path(install_dir).resolve() / 'setup.bash'
    if not setup.is_file():
        raise FileNotFoundError(f'{setup} not found: build the workspace first (make install)')
    base = dict(os.environ if base is None else base)
    out = subprocess.run(['bash', '-c', f'source "{setup}" >/dev/null && env -0'], env=base,
                         check=True, capture_output=True).stdout
    env = dict(item.split('=', 1) for item in out.decode().split('\0') if '=' in item)
    return env


def find_executable(env: dict, name: str) -> str:
    """The path ``ros2 run ehcascade_ros <name>`` would start, looked up in env's ament index."""
    for prefix in env.get('AMENT_PREFIX_PATH', '').split(os.pathsep):
        if not prefix:
            continue
        marker = Path(prefix) / 'share' / 'ament_index' / 'resource_index' / 'packages' / PACKAGE
        if marker.is_file():
            exe = Path(prefix) / 'lib' / PACKAGE / name
            if exe.is_file() and os.access(exe, os.X_OK):
                return str(exe)
            raise FileNotFoundError(f'{PACKAGE} is installed at {prefix} but has no executable '
                                    f'{name!r} in lib/{PACKAGE}')
    raise FileNotFoundError(f'{PACKAGE} not found on AMENT_PREFIX_PATH')


#: [s] on top of a node's own stop limits (nodes/process.py STOP_WAIT): its loop's end, its
#: final counts, its files' closing and the interpreter's exit, on a loaded 2-core machine (an
#: estimate: a stop beyond it is a hang, and the node's stacks go to its log)
STOP_SLACK = 5.0


class NodeProcess:
    """One node started from its executable, in its own session, output to a log file."""

    def __init__(self, name: str, exe: str, args: list[str], env: dict, log_dir: Path,
                 preexec=None):
        self.name = name
        log_dir.mkdir(parents=True, exist_ok=True)
        self.log_path = log_dir / f'{name}.log'
        self._log = open(self.log_path, 'w')
        self.proc = subprocess.Popen([exe] + args, env=env, stdout=self._log,
                                     stderr=subprocess.STDOUT, start_new_session=True,
                                     preexec_fn=preexec)

    def alive(self) -> bool:
        return self.proc.poll() is None

    def interrupt(self) -> None:
        """SIGINT to the process group, once (a second would cut its orderly stop short)."""
        if self.proc.poll() is None and not getattr(self, '_interrupted', False):
            self._interrupted = True
            try:
                os.killpg(self.proc.pid, signal.SIGINT)
            except ProcessLookupError:
                pass

    def stop(self, timeout: float | None = None) -> int:
        """SIGINT to the process group (unless sent already), then wait ``timeout`` [s] (default:
        the node's own longest orderly stop and STOP_SLACK); SIGKILL if it does not exit in time."""
        if timeout is None:
            from ..nodes.process import STOP_WAIT
            timeout = STOP_WAIT + STOP_SLACK
        if self.proc.poll() is None:
            self.interrupt()
            try:
                self.proc.wait(timeout)
            except subprocess.TimeoutExpired:
                # where it hangs, into its log (the nodes dump their threads' stacks on SIGUSR1),
                # then the whole group killed (a group already gone: it exited meanwhile)
                for sig, wait in ((signal.SIGUSR1, 1.0), (signal.SIGKILL, None)):
                    try:
                        os.killpg(self.proc.pid, sig)
                        self.proc.wait(wait)
                    except (ProcessLookupError, subprocess.TimeoutExpired):
                        pass
                self.proc.wait()
        self._log.close()
        return self.proc.returncode

    def log(self) -> str:
        if not self._log.closed:
            self._log.flush()
        return self.log_path.read_text()


def ros_args(files) -> list[str]:
    args = ['--ros-args']
    for f in files:
        args += ['--params-file', str(f)]
    return args


@dataclass
class GraphRun:
    """What one run of the graph produced."""
    series: dict[str, np.ndarray]
    counts: dict[str, int]
    exit_codes: dict[str, int]
    completed: bool
    wall_time: float
    diagnostics: dict = field(default_factory=dict)
    samples: dict = field(default_factory=dict)   # distinct sample stamps received per topic
    logs: dict[str, str] = field(default_factory=dict)


def call_service(spin_until, client, request, timeout: float = 30.0, resend_after: float = 5.0):
    """An idempotent service request (list, get, describe, set to a value) answered within
    ``timeout`` [s], sent again every ``resend_after`` s without an answer; the response, or None.
    ``spin_until(cond, seconds)`` spins the caller's executor. Fast DDS drops a response whose
    client reader the server has not matched within 100 ms of the request (rmw_fastrtps #390,
    #467: "client will not receive response"), which a loaded machine's discovery can miss after
    the client saw the service ready (a clean clone: /reference/list_parameters unanswered 30 s)."""
    if not spin_until(client.service_is_ready, timeout):
        return None
    t_end = time.monotonic() + timeout
    futures = []
    while time.monotonic() < t_end:
        futures.append(client.call_async(request))
        t_next = min(t_end, time.monotonic() + resend_after)
        if spin_until(lambda: any(f.done() for f in futures), max(0.0, t_next - time.monotonic())):
            return next(f for f in futures if f.done()).result()
    return None


#: a lifecycle transition's goal state (rcl_lifecycle's default state machine)
GOAL_STATE = dict(configure='inactive', activate='active', deactivate='inactive',
                  cleanup='unconfigured', shutdown='finalized')


class Collector:
    """An rclpy node in this process that subscribes to every per-sample topic of the graph and
    keeps what it receives, keyed by sample stamp (reliable, keep-all: it loses nothing);
    ``valve``: also /plant/valve_command (a take a sample more: on two cores a real-time graph
    has no CPU to spare for it)."""

    def __init__(self, node_name: str = 'graph_collector', subscribe_samples: bool = True,
                 valve: bool = False):

        from rclpy.node import Node

        from ..core import topics as T
        from ..nodes import common as c
        self.node = Node(node_name)
        self.data: dict[str, dict[int, tuple]] = {k: {} for k in (
            'lvdt', 'p_b', 'p_t', 'reference', 'desired_force', 'current', 'force_state',
            'position_state', 'valve')}
        self.counts = {k: 0 for k in self.data}
        self.completed = False

        self.arrivals: dict[str, dict[int, float]] = {k: {} for k in self.data}

        def keep(key, values_of):
            def cb(msg):
                self.counts[key] += 1
                stamp = c.stamp_ns(msg.header.stamp)
                self.data[key][stamp] = values_of(msg)
                self.arrivals[key].setdefault(stamp, time.monotonic())   # first arrival [s]
            return cb

        self.subs = {}

        self.keys: dict[str, str] = {}       # subscribed topic -> key of data and counts

        def sub(topic, values_of, key):
            if subscribe_samples:
                self.keys[topic.name] = key
                self.subs[topic.name] = c.subscription(self.node, topic, keep(key, values_of))
        sub(T.LVDT, lambda m: (m.position[0], m.velocity[0] if len(m.velocity) else math.nan),
            'lvdt')
        sub(T.PRESSURE_B, lambda m: (m.fluid_pressure,), 'p_b')
        sub(T.PRESSURE_T, lambda m: (m.fluid_pressure,), 'p_t')
        sub(T.REFERENCE, lambda m: (m.points[0].positions[0], m.points[0].velocities[0]),
            'reference')
        sub(T.DESIRED_FORCE, lambda m: (m.vector.x, m.vector.y), 'desired_force')
        sub(T.CURRENT, lambda m: (m.effort[0],), 'current')
        sub(T.FORCE_STATE, lambda m: tuple(m.position), 'force_state')
        sub(T.POSITION_STATE, lambda m: tuple(m.position), 'position_state')
        if valve:
            sub(T.VALVE_COMMAND, lambda m: (m.effort[0],), 'valve')

        self.diagnostics: dict[str, dict[str, str]] = {}     # each node's latest values
        self.diagnostics_heard = 0
        self.diagnostics_changed = 0     # messages that said something new (not a repeat)

        def diag(msg):
            self.diagnostics_heard += 1
            for st in msg.status:
                name, values = st.name.lstrip('/'), {kv.key: kv.value for kv in st.values}
                if self.diagnostics.get(name) != values:
                    self.diagnostics_changed += 1
                self.diagnostics[name] = values
        self.diag_sub = c.subscription(self.node, T.DIAGNOSTICS, diag, c.MONITOR_QOS)

        def done(msg):
            if msg.data:
                self.completed = True
        c.subscription(self.node, T.COMPLETE, done)
        from lifecycle_msgs.srv import ChangeState, GetState
        self.lifecycle = self.node.create_client(ChangeState, '/plant/change_state')
        self.get_state = self.node.create_client(GetState, '/plant/get_state')

    def unmatched(self, topics) -> list[str]:
        """Those of ``topics`` (as subscribed) that have no publisher matched yet."""
        return [t for t in topics if self.subs[t].get_publisher_count() == 0]

    def plant_finished(self) -> bool:
        """The plant's /diagnostics say its run has ended (completed, or ended by the
        interlock): its final counters are in :attr:`diagnostics`."""
        return self.diagnostics.get('plant', {}).get('completed') == 'True'

    def plant_samples(self) -> int:
        """The plant's sample count in its latest /diagnostics (0 before any)."""
        return int(self.diagnostics.get('plant', {}).get('sample', 0))

    def unmatched_writers(self, topics) -> list[str]:
        """Those of ``topics`` whose writer has not yet reported (in its node's once-a-second
        /diagnostics, 'subscribers <topic>') as many matched subscriptions as this process sees
        on the graph: matching is pairwise, and a writer that has not matched this collector yet
        would publish the first samples past it."""
        reported: dict[str, int] = {}
        for values in self.diagnostics.values():
            for key, value in values.items():
                if key.startswith('subscribers '):
                    reported[key[len('subscribers '):]] = int(value)
        names = {t: self.subs[t].topic_name for t in topics}   # resolved, as the writers name them
        return [t for t in topics
                if reported.get(names[t], -1) < self.node.count_subscribers(names[t])]

    def series(self) -> dict[str, np.ndarray]:
        """Per-sample arrays over the stamps the plant published, in time order (the names of
        core.runner.SERIES where the topics carry them)."""
        from ..core.timebase import stamp_seconds
        from ..nodes.force_loop import STATE_FIELDS
        stamps = sorted(self.data['lvdt'])
        nan = math.nan

        def col(key, i, default=nan):
            d = self.data[key]
            return np.array([d[s][i] if s in d else default for s in stamps], dtype=float)
        fs = [n for n, _ in STATE_FIELDS]
        return dict(
            t=np.array([stamp_seconds(s) for s in stamps]),
            stamp_ns=np.array(stamps, dtype=np.int64),
            x_meas=col('lvdt', 0), v_meas=col('lvdt', 1), x_d=col('reference', 0),
            v_d=col('reference', 1), p_b_abs=col('p_b', 0), p_t_abs=col('p_t', 0),
            F_pd=col('desired_force', 0), dF_pd=col('desired_force', 1),
            current=col('current', 0), F_p=col('force_state', fs.index('pressure_force')),
            S=col('force_state', fs.index('sliding_surface')), valve=col('valve', 0))


class Graph:
    """The graph's nodes as separate processes plus a :class:`Collector` in this process.

        with Graph(files, install_dir=..., log_dir=...) as g:
            g.start()                 # sample 0 once the collector hears every topic
            g.spin_until(lambda: g.collector.completed, timeout)
        g.result()                    # after the with-block: exit codes, series, logs

    This process's own rclpy gets the same DDS settings as the children (set in os.environ
    before rclpy.init). ``plant`` is started with autostart false and brought up through its
    lifecycle services (configure, then activate once the collector is matched), so nothing it
    publishes is missed.
    """

    def __init__(self, files, *, install_dir, log_dir, domain_id=None, extra_args=(),
                 node_args=None, nodes=None, record=None, collect=True, preexec=None,
                 collect_valve=False, program_args=None):
        from ..core.config import layered_params
        mine = private_dds_env(dict(os.environ), domain_id)
        os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = mine['ROS_AUTOMATIC_DISCOVERY_RANGE']
        os.environ['ROS_DOMAIN_ID'] = mine['ROS_DOMAIN_ID']
        os.environ['FASTRTPS_DEFAULT_PROFILES_FILE'] = mine['FASTRTPS_DEFAULT_PROFILES_FILE']
        self.env = private_dds_env(workspace_env(install_dir), int(os.environ['ROS_DOMAIN_ID']))
        self.files = [str(f) for f in files]
        cascade = layered_params(self.files)['position_loop'].get('mode', 'cascade') == 'cascade'
        self.names = nodes or (NODES_CASCADE if cascade else NODES_PIDF)
        self.record = str(record) if record else None
        self.collect = collect
        self.collect_valve = collect_valve
        if self.record:
            self.names = ('recorder',) + tuple(self.names)
        self.args = ros_args(self.files) + list(extra_args)
        self.node_args = node_args or {}
        self.program_args = program_args or {}   # node -> its own arguments (before --ros-args)
        self.preexec = preexec or {}     # node -> function run in the child before exec (tests)
        self.log_dir = Path(log_dir)
        self.procs: dict[str, NodeProcess] = {}
        self.exit_codes: dict[str, int] = {}
        self.logs: dict[str, str] = {}
        self.t_start = None

    def __enter__(self):
        import rclpy
        from rclpy.experimental import EventsExecutor
        rclpy.init()
        self.executor = EventsExecutor()
        self.collector = Collector(subscribe_samples=self.collect, valve=self.collect_valve)
        self.node = self.collector.node
        self.executor.add_node(self.node)
        self.t0 = time.monotonic()
        for n in self.names:
            extra = list(self.node_args.get(n, ()))
            if n == 'plant':
                extra += ['-p', 'autostart:=false']
                if self.record:
                    extra += ['-p', 'wait_for_recorder:=true']
            if n == 'recorder':
                extra += ['-p', f'output:={self.record}']
            self.procs[n] = NodeProcess(n, find_executable(self.env, n),
                                        list(self.program_args.get(n, ())) + self.args + extra,
                                        self.env, self.log_dir, self.preexec.get(n))
        return self

    def spin_until(self, cond, timeout: float, stop_on_death: bool = True) -> bool:
        """Spin this process's executor until cond() or timeout [s] or (with stop_on_death) a node
        process died."""
        t = time.monotonic()
        while not cond():
            if time.monotonic() - t > timeout or (
                    stop_on_death and not all(p.alive() for p in self.procs.values())):
                return cond()
            self.executor.spin_once(timeout_sec=0.05)
        return True

    def call(self, client, request, timeout: float = 30.0, resend_after: float = 5.0):
        """:func:`call_service` spinning this graph's executor."""
        return call_service(lambda c, t: self.spin_until(c, t, stop_on_death=False), client,
                            request, timeout, resend_after)

    def transition(self, label: str, timeout: float = 30.0) -> None:
        """The plant's lifecycle transition ``label`` through its ~/change_state service;
        raises, with the end of the plant's log, unless it succeeds."""
        from lifecycle_msgs.msg import Transition
        from lifecycle_msgs.srv import ChangeState
        col = self.collector
        if not self.spin_until(col.lifecycle.service_is_ready, timeout):
            raise RuntimeError(f'/plant/change_state not served in {timeout} s; logs in '
                               f'{self.log_dir}')
        answer = self.call(col.lifecycle, ChangeState.Request(transition=Transition(label=label)),
                           timeout)
        if answer is None or not answer.success:
            # (a request sent again after a lost response is refused: the state says)
            from lifecycle_msgs.srv import GetState
            state = self.call(col.get_state, GetState.Request(), timeout)
            if state is not None and state.current_state.label == GOAL_STATE[label]:
                return
            host = self.procs.get('plant') or self.procs.get('rig')     # (where /plant is)
            tail = host.log().strip().splitlines()[-3:] if host is not None else []
            # (a refusal the plant did not log: another /plant answered, e.g. a run left over
            # or another on this domain)
            plants = sum(1 for n, ns in self.node.get_node_names_and_namespaces()
                         if n == 'plant' and ns == '/')
            raise RuntimeError(f'/plant {label} ' + ('not answered' if answer is None else
                                                     'refused') + f': {tail}' + (
                f'; {plants} nodes named /plant on ROS_DOMAIN_ID '
                f'{os.environ.get("ROS_DOMAIN_ID")}: another run shares this domain'
                if plants > 1 else ''))

    def start(self, timeout: float = 60.0) -> None:
        """Configure the plant, wait until the collector hears every topic (and its writers it),
        then activate the plant."""
        from ..nodes import common as c
        topics = [c.LVDT, c.PRESSURE_B, c.PRESSURE_T, c.REFERENCE, c.CURRENT, c.POSITION_STATE]
        if 'force_loop' in self.names:
            topics += [c.DESIRED_FORCE, c.FORCE_STATE]
        if not self.collect:
            topics = []
        col = self.collector
        # matching is pairwise, and each side learns of it on its own: this collector's readers
        # must have matched the writers, and the writers (as their nodes' /diagnostics say, once
        # a second) this collector's readers. Hearing every node's /diagnostics also proves that
        # its final counts, published once at the end, will reach this collector
        unheard = lambda: [n for n in self.names if n not in col.diagnostics]   # noqa: E731
        ready = self.spin_until(col.lifecycle.service_is_ready, timeout)
        if ready:
            self.transition('configure', timeout)
        ok = ready and self.spin_until(lambda: not col.unmatched(topics) and not unheard()
                                       and not col.unmatched_writers(topics), timeout)
        if not ok:
            dead = {n: p for n, p in self.procs.items() if not p.alive()}
            if dead:
                raise RuntimeError('; '.join(
                    f'{n} exited with code {p.proc.returncode}: {p.log().strip().splitlines()[-1:]}'
                    for n, p in dead.items()))
            raise RuntimeError(
                f'graph did not come up in {timeout} s: no publisher matched on '
                f'{col.unmatched(topics)}, writers not matched to this collector on '
                f'{col.unmatched_writers(topics)}, no /diagnostics from {unheard()}, '
                f'/plant/change_state ready: {col.lifecycle.service_is_ready()}; logs in '
                f'{self.log_dir}')
        self.transition('activate', timeout)
        self.t_start = time.monotonic()

    def heard_everything(self) -> bool:
        """This collector holds every sample the plant's final counters say it took and every
        answer the node publishing the current says it gave (its /diagnostics 'samples'). A
        quiet drain alone is not enough: on a loaded machine a reliable delivery that was lost is
        repeated only at its writer's next heartbeat, after a quiet spell (a clean clone's drain
        ended with 465 of 600 samples heard)."""
        col = self.collector
        if len(col.data['lvdt']) < col.plant_samples():
            return False
        writer = 'force_loop' if 'force_loop' in self.names else 'position_loop'
        answered = int(col.diagnostics.get(writer, {}).get('samples', 0))
        if len(col.data['current']) < answered:
            return False
        # and on every other per-sample topic as many messages as its writers say they published
        # (a clean clone's collector missed the last /reference and /force_loop/state messages
        # once the checks above were met)
        published: dict[str, int] = {}
        for values in col.diagnostics.values():
            for k, v in values.items():
                if k.startswith('published '):
                    topic = k[len('published '):]
                    published[topic] = published.get(topic, 0) + int(v)
        return all(col.counts[key] >= published.get(col.subs[topic].topic_name, 0)
                   for topic, key in col.keys.items())

    def drain(self, quiet: float = 0.3, longest: float = 30.0) -> None:
        """Spin until nothing new has arrived for ``quiet`` seconds (``longest`` at most). New:
        a sample, or a /diagnostics message that changed a node's values: the once-a-second
        repeats of five nodes leave no 0.3 s quiet (seen: a drain that never ended)."""
        last, since, t_end = -1, time.monotonic(), time.monotonic() + longest
        while time.monotonic() - since < quiet and time.monotonic() < t_end:
            self.executor.spin_once(timeout_sec=0.05)
            total = sum(self.collector.counts.values()) + self.collector.diagnostics_changed
            if total != last:
                last, since = total, time.monotonic()

    def recorder_has_the_run(self) -> bool:
        """The recorder's /diagnostics say its file holds the plant's final counters and every
        per-sample message they count. The recorder is not in the loop and can lag: publishers
        stopped before it has received what they sent take the rest with them (seen on clean
        clones: a recording that held 'armed' as a tripped plant's last word)."""
        d = self.collector.diagnostics.get('recorder', {})
        return d.get('plant_final_counters_recorded') == 'True' and \
            d.get('plant_messages_not_received') == '0'

    def recorder_settled(self):
        """A condition for :meth:`spin_until`: the recorder's per-sample 'received' counts (its
        once-a-second /diagnostics) unchanged while ten more /diagnostics came (every live node
        reports once a second: two of its own at least) — a run it could not record whole, a
        plant that did not wait for it or died."""
        from ..nodes.recorder import DIRECT_TOPICS      # the per-sample topics
        col, last = self.collector, {}

        def settled() -> bool:
            cur = {k: v for k, v in col.diagnostics.get('recorder', {}).items()
                   if k.startswith('received ') and k[len('received '):] in DIRECT_TOPICS}
            if cur != last.get('counts'):
                last.update(counts=cur, heard=col.diagnostics_heard)
                return False
            return bool(cur) and col.diagnostics_heard >= last['heard'] + 10
        return settled

    def __exit__(self, *exc):
        import rclpy
        recorder = self.procs.get('recorder')
        if recorder is not None and recorder.alive() and self.collector.plant_finished():
            settled = self.recorder_settled()
            self.spin_until(lambda: self.recorder_has_the_run() or settled(), 30.0,
                            stop_on_death=False)
        # every node at once, as a Ctrl-C to a launch (each then waits, bounded, for its
        # subscribers' acknowledgements: stopped one by one, a node whose peer had died held the
        # rest for that wait while the plant ran on); the recorder last, so it still records the
        # others' final words
        order = [n for n in self.procs if n != 'recorder'] + [n for n in self.procs if n == 'recorder']
        for n in order[:-1] if order and order[-1] == 'recorder' else order:
            self.procs[n].interrupt()
        self.exit_codes = {n: self.procs[n].stop() for n in order}
        self.logs = {n: p.log_path.read_text() for n, p in self.procs.items()}
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown()
        return False

    def result(self, wall: float) -> GraphRun:
        col = self.collector
        return GraphRun(series=col.series(), counts=dict(col.counts), exit_codes=self.exit_codes,
                        completed=col.completed, wall_time=wall, logs=self.logs,
                        diagnostics=dict(col.diagnostics),
                        samples={k: len(v) for k, v in col.data.items()})


def run_graph(files, *, install_dir, log_dir, domain_id=None, timeout=300.0,
              extra_args=(), record=None, collect=True, node_args=None,
              collect_valve=False) -> GraphRun:
    """Start the graph with ``files`` as params files, run it until the plant reports completion
    (or ``timeout`` wall seconds), stop every node by SIGINT, and return what it published. With
    ``record`` a recorder process writes the run to that MCAP file (the plant waits for it)."""
    with Graph(files, install_dir=install_dir, log_dir=log_dir, domain_id=domain_id,
               extra_args=extra_args, record=record, collect=collect, node_args=node_args,
               collect_valve=collect_valve) as g:
        g.start(timeout)
        g.spin_until(lambda: g.collector.completed, timeout)
        wall = time.monotonic() - g.t_start
        # the plant's final counters (published with the completion, repeated once a second)
        g.spin_until(g.collector.plant_finished, 10.0)
        if collect:
            g.spin_until(g.heard_everything, 30.0)
        g.drain()
    return g.result(wall)
