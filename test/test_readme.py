"""The README's commands, run as written: its shell blocks are read from the README and each line
given to bash, with ``ros2`` the verbs of ros2_verbs.py (the ros2 CLI is not on PyPI; each verb
goes through the interface ros2cli's does: the ament index, the parameter and lifecycle
services, the MCAP summary). Lines ending in ``&`` run in the background; a node that waits after
its run is stopped by SIGINT, as its user would."""

import os
import re
import signal
import socket
import subprocess
import sys
from pathlib import Path

from helpers import Watch, finish

REPO = Path(__file__).resolve().parents[1]
VERBS = Path(__file__).resolve().parent / 'ros2_verbs.py'


def _blocks() -> list[list[str]]:
    """The README's ``sh`` blocks, each as its command lines (continuations joined)."""
    text = (REPO / 'README.md').read_text()
    out = []
    for body in re.findall(r'```sh\n(.*?)```', text, re.S):
        lines = body.replace('\\\n', ' ').splitlines()
        out.append([ln.strip() for ln in lines if ln.strip() and not ln.lstrip().startswith('#')])
    return out


def _block(first_words: str) -> list[str]:
    found = [b for b in _blocks() if any(ln.startswith(first_words) for ln in b)]
    assert len(found) == 1, f'the README has {len(found)} sh blocks with {first_words!r}'
    return found[0]


class Shell:
    """Lines of the README run by bash in ``cwd`` (``config`` there is the repository's), with the
    block's variable assignments before each and ``ros2`` on PATH the verbs; each line exec'd, so
    its process is the node's (its PID, its process group, its exit code)."""

    def __init__(self, cwd: Path, env: dict, preamble: list[str]):
        self.cwd, self.env = cwd, dict(env)
        (cwd / 'config').symlink_to(REPO / 'config')
        bin_dir = cwd / '.bin'
        bin_dir.mkdir()
        (bin_dir / 'ros2').write_text(f'#!/bin/sh\nexec "{sys.executable}" "{VERBS}" "$@"\n')
        (bin_dir / 'ros2').chmod(0o755)
        self.env['PATH'] = f'{bin_dir}{os.pathsep}{self.env.get("PATH", "")}'
        self.preamble = preamble
        self.procs: list[subprocess.Popen] = []

    def start(self, line: str) -> subprocess.Popen:
        script = '\n'.join(self.preamble + ['exec ' + line.rstrip('&').strip()])
        p = subprocess.Popen(['bash', '-c', script], cwd=self.cwd, env=self.env, text=True,
                             stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                             start_new_session=True)
        self.procs.append(p)
        return p

    def run(self, line: str, timeout: float = 120) -> str:
        """A foreground line: its output; it must exit 0."""
        p = self.start(line)
        out = finish(p, timeout)
        assert p.returncode == 0, (line, p.returncode, out)
        return out

    def stop(self, p: subprocess.Popen, timeout: float = 60) -> str:
        """SIGINT to its process group, as Ctrl-C; it must exit 0."""
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGINT)
        out = finish(p, timeout)
        assert p.returncode == 0, (p.args, p.returncode, out)
        return out

    def close(self) -> None:
        for p in self.procs:
            if p.poll() is None:
                os.killpg(p.pid, signal.SIGKILL)
                p.wait()


def _param(w, node: str, name: str):
    from rcl_interfaces.srv import GetParameters
    from rclpy.parameter import parameter_value_to_python

    from ehcascade_ros.tools.graph import call_service
    client = w.node.create_client(GetParameters, f'{node}/get_parameters')
    answer = call_service(w.spin_until, client, GetParameters.Request(names=[name]))
    assert answer is not None, f'no answer from {node}/get_parameters'
    return parameter_value_to_python(answer.values[0])


def _state(w, node: str) -> str:
    from lifecycle_msgs.srv import GetState

    from ehcascade_ros.tools.graph import call_service
    client = w.node.create_client(GetState, f'{node}/get_state')
    answer = call_service(w.spin_until, client, GetState.Request())
    assert answer is not None, f'no answer from {node}/get_state'
    return answer.current_state.label


def test_the_quick_start_tuning_and_looking_at_a_run_as_written(tmp_path, ws_env):
    """The quick start's graph records a run (the plant waits after it, the others with it, until
    Ctrl-C); the tuning lines set K, phi and k_p on the running loops (read back through
    get_parameters); every node exits 0 on SIGINT; then the composed rig records its own run; then
    each line of "Look at a run": the report writes its metrics, regress re-runs the controller,
    replay publishes the recording until Ctrl-C, bag info lists the recorded topics, the viewer
    serves Foxglove's port."""
    from ehcascade_ros.recording.mcapio import read_info
    quick = _block('ros2 run ehcascade_ros recorder')
    preamble = [ln for ln in quick if re.match(r'^[A-Z]+=', ln)]
    nodes = [ln for ln in quick if ln.startswith('ros2 run')]
    sh = Shell(tmp_path, ws_env, preamble)
    try:
        with Watch(ws_env, 'readme_watch') as w:
            background = [ln for ln in nodes if ln.endswith('&')]
            plant_line = next(ln for ln in nodes if ' plant ' in ln and not ln.endswith('&'))
            procs = [sh.start(ln) for ln in background] + [sh.start(plant_line)]
            assert w.spin_until(lambda: w.col.completed, 120, procs[-1]), \
                [finish(p, 1) for p in procs]
            tune = _block('ros2 param set')
            for line in tune:
                assert 'Set parameter successful' in sh.run(line), line
                node, name, value = line.split()[3:6]
                assert _param(w, node, name) == float(value), line
            for p in procs:
                sh.stop(p)
        info = read_info(tmp_path / 'run.mcap')
        assert info.counts['/lvdt'] > 0 and info.counts['/servovalve_current'] > 0, info.counts
        rig_line = next(ln for ln in nodes if ' rig ' in ln)
        sh.run(rig_line)
        assert read_info(tmp_path / 'run2.mcap').counts['/lvdt'] > 0

        look = _block('ros2 run ehcascade_ros report')
        for line in look:
            if 'replay' in line or 'viewer' in line:
                continue
            out = sh.run(line, timeout=300)
            if 'bag info' in line:
                assert 'Storage id:        mcap' in out, out
                assert (f"Topic: /lvdt | Type: sensor_msgs/msg/JointState | Count: "
                        f"{info.counts['/lvdt']} | Serialization Format: cdr") in out, out
        assert (tmp_path / 'report' / 'metrics.json').is_file()
        with Watch(ws_env, 'readme_replay') as w:
            from sensor_msgs.msg import JointState
            heard = []
            w.node.create_subscription(JointState, '/lvdt', heard.append, 10)
            p = sh.start(next(ln for ln in look if 'replay' in ln))
            assert w.spin_until(lambda: len(heard) >= 10, 60, p), finish(p, 1)
            sh.stop(p)
        p = sh.start(next(ln for ln in look if 'viewer' in ln))
        port = int(re.search(r'ws://localhost:(\d+)', (REPO / 'README.md').read_text()).group(1))
        assert _wait_for_port(port, p), finish(p, 1)
        sh.stop(p)
    finally:
        sh.close()


def test_the_lifecycle_lines_as_written(tmp_path, ws_env):
    """The plant started as the README says (the quick start's, with ``-p autostart:=false``)
    waits unconfigured; each ``ros2 lifecycle set`` line then succeeds and leaves the plant in the
    transition's goal state (read back through get_state)."""
    from ehcascade_ros.tools.graph import GOAL_STATE
    quick = _block('ros2 run ehcascade_ros recorder')
    assert '-p autostart:=false' in (REPO / 'README.md').read_text()
    plant_line = next(ln for ln in quick if ln.startswith('ros2 run ehcascade_ros plant'))
    plant_line = plant_line.split('-p wait_for_recorder')[0] + '-p autostart:=false'
    sh = Shell(tmp_path, ws_env, [ln for ln in quick if re.match(r'^[A-Z]+=', ln)])
    try:
        with Watch(ws_env, 'readme_lifecycle') as w:
            p = sh.start(plant_line)
            assert _state(w, '/plant') == 'unconfigured'
            for line in _block('ros2 lifecycle set'):
                assert 'Transitioning successful' in sh.run(line), line
                node, label = line.split()[3:5]
                assert _state(w, node) == GOAL_STATE[label], line
            sh.stop(p)
    finally:
        sh.close()


def _wait_for_port(port: int, proc, timeout: float = 60.0) -> bool:
    """Whether something accepts a TCP connection on localhost:port within timeout [s]."""
    import time
    t_end = time.monotonic() + timeout
    while time.monotonic() < t_end and proc.poll() is None:
        try:
            with socket.create_connection(('127.0.0.1', port), timeout=1.0):
                return True
        except OSError:
            try:
                proc.wait(timeout=0.1)         # (the poll's pace, and whether it died)
            except subprocess.TimeoutExpired:
                pass
    return False


def test_the_identification_workflow_as_written(tmp_path, ws_env):
    """"Identify it": the rig records the excitation run, identify writes the model, its report
    and figure, design_gain takes its bounds from the identified intervals, and the rig runs
    with the identified model (the recording's /force_loop and /position_loop hold the
    identified values)."""
    import json

    import yaml

    from ehcascade_ros.recording.run import load_run
    quick = _block('ros2 run ehcascade_ros recorder')
    block = _block('ros2 run ehcascade_ros identify')
    assign = lambda lines: [ln for ln in lines if re.match(r'^[A-Z]+=', ln)]   # noqa: E731
    sh = Shell(tmp_path, ws_env, assign(quick) + assign(block))
    try:
        commands = [ln for ln in block if ln.startswith('ros2 ')]
        assert [ln.split()[3] for ln in commands] == ['rig', 'identify', 'design_gain', 'rig']
        sh.run(commands[0], timeout=300)
        sh.run(commands[1], timeout=600)
        for f in ('identified.yaml', 'identified.json', 'fit.png'):
            assert (tmp_path / f).is_file(), f
        est = json.loads((tmp_path / 'identified.json').read_text())['estimates']
        out = sh.run(commands[2], timeout=300)
        e = est['beta_e']
        pct = 100.0 * max(e['high'] - e['value'], e['value'] - e['low']) / e['value']
        assert f'beta_e ±{pct:.3g} %' in out, out
        sh.run(commands[3], timeout=300)
        model = yaml.safe_load((tmp_path / 'identified.yaml').read_text())
        run = load_run(tmp_path / 'run.mcap')
        for node in ('force_loop', 'position_loop'):
            for name, value in model[node]['ros__parameters'].items():
                assert run.values(node)[name] == value, (node, name)
    finally:
        sh.close()
