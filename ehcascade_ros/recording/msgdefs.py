"""Message definitions for MCAP schemas, built from the installed ``.msg`` files the way rosbag2 builds
them (``rosbag2_cpp::LocalMessageDefinitionSource``, encoding ``ros2msg``):

    <root .msg text>
    ================================================================================
    MSG: <dependency as written in the field, e.g. std_msgs/Header>
    <its .msg text>
    ...

dependencies depth-first, each field file's dependencies in sorted order, each type once. The type
hash (``RIHS01_...``) comes from the installed type-description JSON. No rclpy here.
"""

from __future__ import annotations

import json
import os
import re
import sys
from functools import lru_cache
from pathlib import Path

PRIMITIVES = frozenset(('bool', 'byte', 'char', 'float32', 'float64', 'int8', 'uint8', 'int16',
                        'uint16', 'int32', 'uint32', 'int64', 'uint64', 'string', 'wstring'))
#: The field-type pattern rosbag2 uses: a type token at the start of a line, an optional array suffix
_FIELD = re.compile(r'(?:^|\n)\s*([a-zA-Z0-9_/]+)(?:\[[^\]]*\])?\s+')
DELIMITER = '=' * 80


class DefinitionNotFound(LookupError):
    pass


def share_dirs() -> list[Path]:
    """Where packages' share/ directories are: each AMENT_PREFIX_PATH entry, then this venv's."""
    out = [Path(p) / 'share' for p in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep) if p]
    out.append(Path(sys.prefix) / 'share')
    return out


def split_type(type_name: str) -> tuple[str, str]:
    """'sensor_msgs/msg/JointState' or 'sensor_msgs/JointState' -> ('sensor_msgs', 'JointState')."""
    parts = type_name.split('/')
    if len(parts) == 3 and parts[1] == 'msg':
        return parts[0], parts[2]
    if len(parts) == 2:
        return parts[0], parts[1]
    raise ValueError(f'not a message type name: {type_name!r}')


@lru_cache(maxsize=None)
def _interface_file(pkg: str, name: str, ext: str) -> Path:
    for share in share_dirs():
        f = share / pkg / 'msg' / f'{name}.{ext}'
        if f.is_file():
            return f
    raise DefinitionNotFound(f'no {pkg}/msg/{name}.{ext} under {", ".join(map(str, share_dirs()))}')


def msg_text(pkg: str, name: str) -> str:
    return _interface_file(pkg, name, 'msg').read_text()


def dependencies(text: str, pkg: str) -> list[str]:
    """Non-primitive field types of a .msg text, as rosbag2 lists them (sorted, package-qualified)."""
    deps = set()
    for m in _FIELD.finditer(text):
        t = m.group(1)
        if t in PRIMITIVES:
            continue
        deps.add(t if '/' in t else f'{pkg}/{t}')
    return sorted(deps)


@lru_cache(maxsize=None)
def definition(type_name: str) -> str:
    """The full ros2msg definition text of a message type, dependencies included."""
    seen: set[str] = set()

    def rec(pkg, name, depth):
        if depth > 50:
            raise RecursionError(f'message definition of {type_name} nests too deep')
        text = msg_text(pkg, name)
        out = text
        for dep in dependencies(text, pkg):
            if dep in seen:
                continue
            seen.add(dep)
            dpkg, dname = split_type(dep)
            out += '\n' + DELIMITER + '\nMSG: ' + dep + '\n' + rec(dpkg, dname, depth + 1)
        return out

    return rec(*split_type(type_name), 0)


@lru_cache(maxsize=None)
def type_hash(type_name: str) -> str:
    """RIHS01 type hash of a message type, from its installed type-description JSON ('' if none)."""
    pkg, name = split_type(type_name)
    try:
        doc = json.loads(_interface_file(pkg, name, 'json').read_text())
    except DefinitionNotFound:
        return ''
    for h in doc.get('type_hashes', []):
        if h.get('type_name') == f'{pkg}/msg/{name}':
            return h['hash_string']
    return ''


@lru_cache(maxsize=None)
def stamp_first(type_name: str) -> bool:
    """Whether the message's first field is a std_msgs/Header or a builtin_interfaces/Time, so its
    CDR bytes 4..12 hold the stamp (sec int32, nanosec uint32)."""
    pkg, name = split_type(type_name)
    for line in msg_text(pkg, name).splitlines():
        line = line.split('#', 1)[0].strip()
        if not line:
            continue
        first, *rest = line.split(None, 1)
        if rest and '=' in rest[0]:
            continue                                   # a constant, not a field
        return first in ('std_msgs/Header', 'Header', 'builtin_interfaces/Time') or (
            pkg == 'builtin_interfaces' and first == 'Time')
    return False
