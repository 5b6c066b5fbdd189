"""The managed plant through the standard lifecycle services (what ``ros2 lifecycle set`` and
``get`` call): every transition allowed and refused, a hold and a resume that change nothing in a
lockstep run, and the valve at null after a SIGINT in every state (the rig over UDP, every
command its simulated rig received checked)."""

import os
import select
import threading
from pathlib import Path

import numpy as np
import pytest

from ehcascade_ros.nodes.rig import ring_path_of
from ehcascade_ros.tools.graph import Graph
from ehcascade_ros.hardware.udp import FLAG_ENABLE, FrameError, decode_command
from ehcascade_ros.tools.hil import HilServer
from ehcascade_ros.recording.run import load_run

from helpers import CONFIG, controller_files

REPO = Path(__file__).resolve().parents[1]
INSTALL = Path(os.environ.get('EHCASCADE_INSTALL', REPO / 'install'))


def _files(tmp_path, name, plant='', common=''):
    f = tmp_path / f'{name}.yaml'
    f.write_text('/**:\n  ros__parameters:\n' + (common or '    command_delay: 0\n')
                 + 'plant:\n  ros__parameters:\n    autostart: false\n' + plant)
    return [CONFIG / 'scenarios' / 'cv_friction.yaml'] + controller_files('robust') + [f]


def _state(g) -> str:
    from lifecycle_msgs.srv import GetState
    answer = g.call(g.collector.get_state, GetState.Request())
    assert answer is not None, 'no answer from /plant/get_state'
    return answer.current_state.label


def _change(g, label: str) -> bool:
    from lifecycle_msgs.msg import Transition
    from lifecycle_msgs.srv import ChangeState
    # one request, no re-send: a transition is not idempotent (a re-sent configure is refused)
    answer = g.call(g.collector.lifecycle, ChangeState.Request(transition=Transition(label=label)),
                    30.0, resend_after=30.0)
    assert answer is not None, f'no answer to {label}'
    return answer.success


#: (transition, allowed, the state after it): the default state machine's edges, each refused
#: one from where it does not start, and the plant's own refusal (configure after cleanup is
#: allowed only while the run has not started: here it cannot, the plant has no peers)
STEPS = [('activate', False, 'unconfigured'), ('deactivate', False, 'unconfigured'),
         ('cleanup', False, 'unconfigured'), ('configure', True, 'inactive'),
         ('configure', False, 'inactive'), ('deactivate', False, 'inactive'),
         ('activate', True, 'active'), ('configure', False, 'active'),
         ('cleanup', False, 'active'), ('activate', False, 'active'),
         ('deactivate', True, 'inactive'), ('activate', True, 'active'),
         ('deactivate', True, 'inactive'), ('cleanup', True, 'unconfigured'),
         ('configure', True, 'inactive'), ('shutdown', True, 'finalized'),
         ('configure', False, 'finalized'), ('activate', False, 'finalized')]


def test_every_transition_allowed_and_refused_through_the_services(tmp_path):
    """The plant alone (autostart false): each transition of :data:`STEPS` through
    ~/change_state answers as the state machine says and leaves the state ~/get_state then
    reports; a refused one says why in the log, and the node goes on serving."""
    files = _files(tmp_path, 'alone')
    with Graph(files, install_dir=INSTALL, log_dir=tmp_path / 'logs', nodes=('plant',),
               collect=False) as g:
        assert g.spin_until(g.collector.get_state.service_is_ready, 60)
        assert _state(g) == 'unconfigured'
        seen = []
        for label, allowed, after in STEPS:
            seen.append((label, _change(g, label), _state(g)))
        assert seen == STEPS, [(a, b) for a, b in zip(seen, STEPS) if a != b]
        log = g.procs['plant'].log()
        # (by label, rcl_lifecycle refuses and says so; by id, rclpy raised out of the node's
        # executor: the node answers instead, naming the state)
        assert 'No transition matching activate found for current state unconfigured' in log, log
        assert 'No transition matching configure found for current state active' in log, log
    assert g.exit_codes == {'plant': 0}, g.logs


def test_a_transition_by_id_the_state_has_not_is_refused_and_the_node_serves_on(tmp_path):
    from lifecycle_msgs.msg import Transition
    from lifecycle_msgs.srv import ChangeState
    with Graph(_files(tmp_path, 'alone'), install_dir=INSTALL, log_dir=tmp_path / 'logs',
               nodes=('plant',), collect=False) as g:
        assert g.spin_until(g.collector.get_state.service_is_ready, 60)
        request = ChangeState.Request(transition=Transition(id=Transition.TRANSITION_ACTIVATE))
        answer = g.call(g.collector.lifecycle, request, 30.0, resend_after=30.0)
        assert answer is not None and not answer.success
        assert _state(g) == 'unconfigured' and _change(g, 'configure') and _state(g) == 'inactive'
        assert "transition 3 is not available in state 'unconfigured' (available: configure, " \
            "shutdown)" in g.procs['plant'].log(), g.procs['plant'].log()
    assert g.exit_codes == {'plant': 0}, g.logs


def test_a_bad_hardware_name_is_refused_at_configure_naming_it(tmp_path):
    files = _files(tmp_path, 'bad', plant='    hardware: no_such_rig\n')
    with Graph(files, install_dir=INSTALL, log_dir=tmp_path / 'logs', nodes=('plant',),
               collect=False) as g:
        assert g.spin_until(g.collector.get_state.service_is_ready, 60)
        assert not _change(g, 'configure')
        assert _state(g) == 'unconfigured'
        assert "configure refused: hardware 'no_such_rig'" in g.procs['plant'].log()


def test_a_hold_and_a_resume_change_nothing_in_lockstep(tmp_path):
    """The rig (lockstep, recording) deactivated mid-run holds: its sample count stays while it
    is inactive; activated again, it runs to the end. Simulated time stood still over the hold,
    so every recorded reading and current equals the same run without a hold, bit for bit (it
    can fail: the twin with another sensor seed differs)."""
    twin = tmp_path / 'twin.mcap'
    held = tmp_path / 'held.mcap'
    files = _files(tmp_path, 'run', plant='    duration: 30.0\n')
    for out, hold in ((twin, False), (held, True)):
        with Graph(files, install_dir=INSTALL, log_dir=tmp_path / f'logs_{hold}', nodes=('rig',),
                   collect=False, program_args={'rig': ['--record', str(out)]}) as g:
            col = g.collector
            rig = g.procs['rig']
            g.transition('configure')
            g.transition('activate')
            if hold:
                assert g.spin_until(lambda: col.plant_samples() >= 2000, 120), col.diagnostics
                g.transition('deactivate')
                assert _state(g) == 'inactive' and rig.alive()
                g.transition('activate')
            assert g.spin_until(lambda: not rig.alive(), 180, stop_on_death=False)
        assert g.exit_codes == {'rig': 0}, g.logs
        assert 'scenario complete: 60000 samples' in g.logs['rig'], g.logs['rig']
    a, b = load_run(twin), load_run(held)
    for name in ('x_meas', 'p_b_abs', 'p_t_abs', 'current', 'valve_command'):
        assert len(a.series[name]) == len(b.series[name]) == 60000, name
        assert np.array_equal(a.series[name], b.series[name], equal_nan=True), name


class WatchingHil(HilServer):
    """The simulated rig over UDP that keeps every command it was sent, and, once it ends
    (ENABLE cleared), goes on listening until stopped: a command after the last is seen too."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.commands = []

    def _take(self, data, source):
        try:
            self.commands.append(decode_command(data))
        except FrameError:
            pass
        return super()._take(data, source)

    def run(self) -> str:
        self.end_reason = self._serve()
        while not self._stop.is_set():
            if select.select([self.sock], [], [], 0.05)[0]:
                data, source = self.sock.recvfrom(2048)
                self.commands.append(decode_command(data))
        self.sock.close()
        return self.end_reason


@pytest.mark.parametrize('state', ['unconfigured', 'inactive', 'active', 'deactivated'])
def test_a_sigint_in_any_state_leaves_the_valve_at_null(tmp_path, state):
    """The rig over UDP (lockstep, d = 1, until stopped), brought to ``state`` through its
    services, then SIGINT: it exits 0, and the last command its rig received (if any) is 0 A with
    ENABLE cleared; unconfigured or inactive it never sent one (the valve never enabled)."""
    common = '    command_delay: 1\n'
    base = _files(tmp_path, 'base', common=common)
    hil = WatchingHil.from_params(base, mode='lockstep', bind='127.0.0.1:0', log=lambda t: None)
    server = threading.Thread(target=hil.run, daemon=True)
    server.start()
    udp = (f"    duration: 0.0\n    hardware: udp\n    hardware_parameters: "
           f"['address:=127.0.0.1:{hil.port}', 'bind:=127.0.0.1:0']\n")
    files = _files(tmp_path, 'udp', plant=udp, common=common)
    try:
        with Graph(files, install_dir=INSTALL, log_dir=tmp_path / 'logs', nodes=('rig',),
                   collect=False) as g:
            assert g.spin_until(g.collector.get_state.service_is_ready, 60)
            if state != 'unconfigured':
                g.transition('configure')
            if state in ('active', 'deactivated'):
                g.transition('activate')
                # mid-run: the simulated rig has served 400 ticks (0.2 s)
                assert g.spin_until(lambda: hil.tick >= 400, 60), g.procs['rig'].log()
            if state == 'deactivated':
                g.transition('deactivate')
                # the null command comes over UDP, the transition's answer over DDS, in either
                # order: waited for (the first command with ENABLE cleared; every command of the
                # active run before it had it set)
                def disabled():
                    return next((i for i, c in enumerate(hil.commands)
                                 if not c.flags & FLAG_ENABLE), None)
                assert g.spin_until(lambda: disabled() is not None, 10), hil.commands[-3:]
                sent = disabled()
                assert sent >= 400 and hil.commands[sent].current == 0.0, hil.commands[sent]
            g.procs['rig'].interrupt()
            assert g.spin_until(lambda: not g.procs['rig'].alive(), 30, stop_on_death=False)
        assert g.exit_codes == {'rig': 0}, g.logs
        # its shared-memory ring removed in every state (0.6 MiB in /dev/shm each)
        ring = Path(ring_path_of(g.procs['rig'].proc.pid))
        assert not ring.exists(), ring
    finally:
        hil.stop()
        server.join(10)
    if state in ('unconfigured', 'inactive'):
        assert hil.commands == [], hil.commands[:3]
        return
    last = hil.commands[-1]
    assert last.current == 0.0 and not last.flags & FLAG_ENABLE, last
    if state == 'deactivated':
        assert all(not cmd.flags & FLAG_ENABLE for cmd in hil.commands[sent:]), hil.commands[sent:]
