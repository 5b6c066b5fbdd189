"""Helpers for the core tests (no ROS)."""

from pathlib import Path

from ehcascade_ros.core.runner import Scenario

CONFIG = Path(__file__).resolve().parents[1] / 'config'


def scenario(name='nominal', controller='robust', gains='simulation', extra=()):
    files = [CONFIG / 'scenarios' / 'nominal.yaml']
    if name != 'nominal':
        files.append(CONFIG / 'scenarios' / f'{name}.yaml')
    files += [CONFIG / 'gains' / f'{gains}.yaml', CONFIG / 'controllers' / f'{controller}.yaml']
    files += list(extra)
    return Scenario.from_files(files, name, controller)
