"""Shared fixtures. Any test that starts ROS nodes gets a private DDS domain on loopback only."""

import os
import random
from pathlib import Path

import pytest

# DDS stays on this machine, and parallel runs do not see each other: set before any rclpy import.
os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ.setdefault('ROS_DOMAIN_ID', str(random.SystemRandom().randint(100, 200)))


@pytest.fixture(scope='module')
def ws_env():
    """The built workspace's environment (install/, or $EHCASCADE_INSTALL) on this run's
    private domain, for the tests that start the installed executables."""
    from ehcascade_ros.tools.graph import private_dds_env, workspace_env
    install = Path(os.environ.get('EHCASCADE_INSTALL', Path(__file__).resolve().parents[1] /
                                  'install'))
    if not (install / 'setup.bash').is_file():
        pytest.fail(f'no colcon workspace at {install}: run `make install` (make test does)')
    return private_dds_env(workspace_env(install), int(os.environ['ROS_DOMAIN_ID']))


# --- figures: what the tests measure, kept where CI keeps it ------------------------------------
#: the figures the tests measured (the manual quotes them), one JSON line a record per test
#: module under out/test-figures/ (or $EHCASCADE_FIGURES), and every record in the terminal
#: summary: pytest -q drops what a test prints, not what this section shows
FIGURES_DIR = Path(os.environ.get('EHCASCADE_FIGURES', Path(__file__).resolve().parents[1] / 'out'
                                  / 'test-figures'))
_FIGURES: list[str] = []
#: written once the session has finished, and checked by `make test`: a test that ended the
#: pytest process itself with status 0 (an _exit) would otherwise pass a run that stopped early
SESSION_FINISHED = FIGURES_DIR / 'session-finished.json'


def pytest_sessionstart(session):
    FIGURES_DIR.mkdir(parents=True, exist_ok=True)
    for old in FIGURES_DIR.glob('*.jsonl'):       # a run's files are its own
        old.unlink()
    SESSION_FINISHED.unlink(missing_ok=True)


def pytest_sessionfinish(session, exitstatus):
    import json
    SESSION_FINISHED.write_text(json.dumps(dict(exit_status=int(exitstatus),
                                                collected=session.testscollected,
                                                failed=session.testsfailed)) + '\n')


@pytest.fixture
def figures(request):
    """``figures(text, **values)``: record what this test measured (``text`` a line for a person,
    ``values`` numbers with their units in their names)."""
    import json

    def record(text: str, **values):
        row = dict(test=request.node.nodeid, text=text, **values)
        line = json.dumps(row, default=str)
        with open(FIGURES_DIR / f'{request.node.module.__name__}.jsonl', 'a') as fh:
            fh.write(line + '\n')
        _FIGURES.append(f'{request.node.nodeid}: {text}')
        print('\n' + text)
    return record


def pytest_terminal_summary(terminalreporter):
    if _FIGURES:
        terminalreporter.section('figures measured (also in ' + str(FIGURES_DIR) + ')')
        for line in _FIGURES:
            terminalreporter.write_line(line)
