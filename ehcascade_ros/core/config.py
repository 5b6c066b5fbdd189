"""Which parameters each node has, and ROS 2 params files (``node: {ros__parameters: {...}}``).

The same files drive the ROS nodes (``--ros-args --params-file``) and the in-process runner, so a
scenario is written once. Files are layered in order, later values override earlier ones; within a
layer a node's own section overrides the ``/**`` wildcard section, as rcl does.

Scalars are typed the way rcl's params-file parser types them, not the way PyYAML does: ``3e8`` is a
double (PyYAML reads it as a string), ``5`` an integer, ``true``/``false`` (any case) a bool, quoted
scalars strings. See :func:`rcl_scalar`.
"""

from __future__ import annotations

import math
import os
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

from . import topics as registry
from .force_loop import ForceLoopParams
from .gain_design import GainDesignParams, apply_design
from .inputs import InputLimits
from .interlock import InterlockParams
from .lines import LineParams
from .pidf import PidfParams
from .position_loop import PositionLoopParams
from .reference import ReferenceParams
from .robust_check import RobustCheckParams
from .observer import ObserverParams
from .rig import PlantParams, SensorChainParams, SensorParams
from .spec import ParamError, ParamInfo, build, infos, param
from .velocity import VelocityParams


@dataclass(frozen=True)
class CommonParams:
    """Declared by every node of the graph."""
    control_rate: float = param(2000.0, 'Hz', 'control rate: one plant sample and one command per '
                                'period', lo=10.0, hi=1.0e5, source='estimate', read_only=True)
    command_delay: int = param(0, 'periods', 'the command answering sample k acts from tick k + '
                               'command_delay: a fixed delay the plant applies exactly (holding '
                               'the previous command, counted late, when an answer has not come) '
                               'and the loops predict over (predict); 0: at once, as the paper. '
                               'Set the same on every node (/**)', lo=0, hi=100, read_only=True)


@dataclass(frozen=True)
class PlantRunParams:
    duration: float = param(1.2, 's', 'scenario length; 0 runs until stopped', lo=0.0, hi=1.0e7,
                            source='estimate', read_only=True)
    mode: str = param('lockstep', '', 'lockstep: simulated time, each period waits for the command '
                      'answering its sample; realtime: wall-clock periods, latest command held',
                      choices=('lockstep', 'realtime'), read_only=True)
    clock_decimation: int = param(10, 'samples', 'lockstep: publish /clock every this many samples '
                                  '(10 at 2 kHz: a 200 Hz simulated clock). Nothing in the graph '
                                  'times itself by /clock (samples carry stamps), and each /clock '
                                  'message costs every node a callback', lo=1, hi=1000000,
                                  read_only=True)
    wait_for_recorder: bool = param(False, '', 'take sample 0 only once the recorder is active '
                                    '(its lifecycle state: recording), so that the recording holds '
                                    'every sample from sample 0; trip if it leaves that state',
                                    read_only=True)
    autostart: bool = param(True, '', 'configure and activate at start (sample 0 once every topic '
                            'has a peer); false: wait in the unconfigured state for the lifecycle '
                            'transitions (ros2 lifecycle set /plant configure, then activate), so '
                            'that a recorder or test harness is matched before sample 0',
                            read_only=True)
    startup_timeout: float = param(10.0, 's', 'wall time to wait at the start, for the peer nodes '
                                   '(lockstep) or the recorder (wait_for_recorder), before saying '
                                   'what is missing (it keeps waiting)', lo=0.1, hi=3600.0)
    resend_timeout: float = param(0.5, 's', 'lockstep: wall time after which an unanswered sample is '
                                  'published again (answers are idempotent per sample)', lo=0.01,
                                  hi=3600.0)
    hardware: str = param(
        'sim', '', 'the hardware component the plant node runs: a name registered under the entry '
        'point group ehcascade_ros.hardware (sim: the simulated rig; udp: a rig reached over UDP, '
        'doc/udp.md) or package.module:Class', read_only=True)
    hardware_parameters: list = param(
        ['none'], '', "the component's own parameters, each name:=value (ros2_control's hardware "
        'parameters; udp: address:=HOST:PORT, timeout:=SECONDS, ...); ["none"]: none',
        read_only=True)
    command_ramp_time: float = param(
        0.04, 's', 'real time, composed rig (rig): a command whose successor did not come in time is '
        'carried on along the rate its force loop gave with it (eq H: the pressure force keeps its '
        'rate while the actuator follows the reference acceleration; a first-order hold of the '
        'output) for at most this long, then held; 0: held from the start (zero-order hold). '
        'Estimate: in-process holds of 20 ms ran at a third of the zero-order error, of 40 ms at '
        'half. The separate plant always holds (its commands carry no rate)', lo=0.0, hi=1.0,
        source='estimate', read_only=True)


@dataclass(frozen=True)
class ReportParams:
    metrics_start: float = param(0.2, 's', 'metrics cover t >= metrics_start (default: after the '
                                 '0.2 s ramp-in, i.e. the last five cycles of the default sine)',
                                 lo=0.0, hi=1.0e7, source='estimate', read_only=True)


#: Topics of the graph and their types (what the recorder records by default): the registry's
GRAPH_TOPICS = {t.path: t.type for t in registry.TOPICS if t.recorded}
#: the topics stamped by the run's clock (the sample's stamp: simulated time in lockstep, the
#: wall clock in real time), which a recording logs at their stamp; every other message (/rosout
#: is stamped by the wall clock in lockstep too, /diagnostics by each node's clock, topics of
#: other nodes) is logged at the recorder's clock, as rosbag2 does
RUN_CLOCK_TOPICS = frozenset(t.path for t in registry.TOPICS if t.run_clock)


@dataclass(frozen=True)
class RecorderParams:
    output: str = param('', '', 'MCAP file to write; empty: ehcascade_<UTC date_time>.mcap in the '
                        'working directory', read_only=True)
    overwrite: bool = param(False, '', 'replace an existing output file (else refuse to start)',
                            read_only=True)
    scenario: str = param('', '', 'scenario name stored in the recording', read_only=True)
    controller: str = param('', '', 'controller label stored in the recording', read_only=True)
    topics: list = param(list(GRAPH_TOPICS), '', 'topics recorded from the start', read_only=True)
    record_all: bool = param(True, '', 'also record every other topic that appears', read_only=True)
    wait_for_topics: list = param([t.path for t in registry.CASCADE_PATH], '',
                                  'topics that must have a publisher before the recorder goes '
                                  'active (a plant with wait_for_recorder starts then; the default '
                                  'is the cascade graph, controllers/pidf.yaml sets the PIDF one)',
                                  read_only=True)
    chunk_size: int = param(512 * 1024, 'byte', 'MCAP chunk size before compression', lo=4096,
                            hi=64 * 1024 * 1024, read_only=True)
    compression: str = param('zstd', '', 'chunk compression', choices=('zstd', 'lz4', 'none'),
                             read_only=True)
    flush_period: float = param(1.0, 's', 'wall time between forced chunk flushes (bounds what a '
                                'crash of the recorder can lose)', lo=0.05, hi=3600.0)


@dataclass(frozen=True)
class ReplayParams:
    input: str = param('', '', 'recorded run to replay (.mcap)', read_only=True)
    rate: float = param(1.0, '1', 'playback rate factor (2.0: twice as fast)', lo=1e-3, hi=1e4,
                        lo_open=False, read_only=True)
    start_offset: float = param(0.0, 's', 'skip this much of the log from its first message',
                                lo=0.0, hi=1e7, read_only=True)
    loop: bool = param(False, '', 'start over at the end', read_only=True)
    loops: int = param(0, 'passes', 'with loop: how many times to play the file in all, then '
                       'exit 0; 0: until stopped (SIGINT)', lo=0, hi=1000000, read_only=True)
    max_gap: float = param(1.0, 's', 'a jump of the log time larger than this between two '
                           'records (forward or back) is skipped with a warning: the next '
                           'record goes out at once (a file recorded with wall-clock /rosout '
                           'records among simulated-time samples)', lo=0.0, lo_open=True,
                           hi=1e9, read_only=True)
    topics: list = param(['*'], '', 'topics to replay; ["*"]: all', read_only=True)
    remap: list = param(['none'], '', 'topic remappings "from:=to"; ["none"]: none',
                        read_only=True)
    clock: bool = param(True, '', 'publish /clock from the log times', read_only=True)
    clock_frequency: float = param(200.0, 'Hz', 'rate of /clock messages (wall clock)', lo=1.0,
                                   hi=1e5, read_only=True)
    wait_for_subscribers: float = param(2.0, 's', 'before playing, wait up to this long for every '
                                        'replayed topic to have a subscriber (messages to nobody '
                                        'are lost: the topics are volatile)', lo=0.0, hi=3600.0,
                                        read_only=True)


@dataclass(frozen=True)
class ViewerParams:
    host: str = param('127.0.0.1', '', 'address the Foxglove WebSocket server binds to ("0.0.0.0": '
                      'every interface, for a viewer on another machine)', read_only=True)
    port: int = param(8765, 'TCP port', 'port of the WebSocket server (0: any free port, logged '
                      'at start)', lo=0, hi=65535, read_only=True)
    topics: list = param(['*'], '', 'topics served; ["*"]: every topic of the graph, as they '
                         'appear', read_only=True)
    discovery_period: float = param(1.0, 's', 'how often new topics are looked for (wall clock)', lo=0.05,
                                    hi=60.0, read_only=True)


#: The parameter groups of each node, in declaration order.
NODE_GROUPS: dict[str, tuple[type, ...]] = {
    'plant': (CommonParams, PlantParams, LineParams, SensorParams, PlantRunParams,
              InterlockParams),
    'reference': (CommonParams, ReferenceParams),
    'position_loop': (CommonParams, PositionLoopParams, PidfParams, VelocityParams, ObserverParams,
                      SensorChainParams, GainDesignParams, InputLimits),
    'force_loop': (CommonParams, ForceLoopParams, SensorChainParams, GainDesignParams,
                   RobustCheckParams, InputLimits),
    'recorder': (CommonParams, RecorderParams, ReportParams),
    'replay': (ReplayParams,),
    'viewer': (ViewerParams,),
}

GRAPH_NODES = registry.PARAMETER_NODES

#: Parameters rclpy declares on every node itself.
RCLPY_BUILTIN = ('use_sim_time',)


def node_infos(node: str) -> dict[str, ParamInfo]:
    out: dict[str, ParamInfo] = {}
    for group in NODE_GROUPS[node]:
        for info in infos(group):
            if info.name in out:
                raise RuntimeError(f'parameter {info.name} declared twice on {node}')
            out[info.name] = info
    return out


def designed_values(node: str, values: dict[str, Any]):
    """Every parameter of ``node``: the ``values`` given (a params file's, -p), the rate-aware
    design's for the gains not given (with ``gain_design: rate_aware``, :mod:`.gain_design`),
    the defaults for the rest. Returns (values, the design's report or None)."""
    full = {name: (list(i.default) if isinstance(i.default, (list, tuple)) and i.type is list
                   else i.default) for name, i in node_infos(node).items()}
    full.update({k: v for k, v in values.items() if k not in RCLPY_BUILTIN})
    return apply_design(node, full, set(values))


def build_groups(node: str, values: dict[str, Any]) -> dict[type, Any]:
    """Split a node's flat parameter values into its group dataclasses (validated)."""
    known = node_infos(node)
    unknown = sorted(k for k in values if k not in known and k not in RCLPY_BUILTIN)
    if unknown:
        raise ParamError(f'{node}: unknown parameter(s) {", ".join(unknown)}')
    out = {}
    for group in NODE_GROUPS[node]:
        names = {i.name for i in infos(group)}
        out[group] = build(group, {k: v for k, v in values.items() if k in names}, where=node)
    return out


# --- params files ------------------------------------------------------------------------------

_TRUE = ('Y', 'y', 'yes', 'Yes', 'YES', 'true', 'True', 'TRUE', 'on', 'On', 'ON')
_FALSE = ('N', 'n', 'no', 'No', 'NO', 'false', 'False', 'FALSE', 'off', 'Off', 'OFF')
_SPECIAL = {'.nan': math.nan, '.NaN': math.nan, '.NAN': math.nan, '.inf': math.inf, '.Inf': math.inf,
            '.INF': math.inf, '+.inf': math.inf, '+.Inf': math.inf, '+.INF': math.inf,
            '-.inf': -math.inf, '-.Inf': -math.inf, '-.INF': -math.inf}
_C_INT = re.compile(r'^[-+]?(0[xX][0-9a-fA-F]+|0[0-7]*|[1-9][0-9]*)$')
_C_FLOAT = re.compile(r'^[-+]?((\d+\.?\d*|\.\d+)([eE][-+]?\d+)?|inf(inity)?|nan)$', re.IGNORECASE)


def rcl_scalar(text: str, quoted: bool) -> Any:
    """Type a scalar as rcl_yaml_param_parser (``get_value()`` in parse.c) does: a quoted scalar is a
    string; then the exact words Y/y/yes/true/on (and their capitalised forms) are true, N/n/no/false/
    off false; then what C's strtoll(base 0) reads whole is an integer (so 0x10 is 16 and 010 is 8);
    then .nan/.inf or what strtod reads whole is a double (so 3e8 is a double); anything else is a
    string."""
    if quoted:
        return text
    if text in _TRUE:
        return True
    if text in _FALSE:
        return False
    if _C_INT.match(text):
        sign = -1 if text[0] == '-' else 1
        body = text.lstrip('+-')
        if body[:2] in ('0x', '0X'):
            return sign * int(body[2:], 16)
        if len(body) > 1 and body[0] == '0':
            return sign * int(body, 8)
        return sign * int(body)
    if text in _SPECIAL:
        return _SPECIAL[text]
    if _C_FLOAT.match(text):
        return float(text)
    return text


_PLAIN = 'tag:ehcascade_ros,2024:plain'


class _Loader(yaml.SafeLoader):
    """Keeps every plain scalar's text, so :func:`rcl_scalar` types it as rcl would; a quoted scalar
    or one tagged ``!!str`` stays a string, as in rcl."""

    def resolve(self, kind, value, implicit):
        if kind is yaml.ScalarNode:
            return _PLAIN if implicit[0] else 'tag:yaml.org,2002:str'
        return super().resolve(kind, value, implicit)

    def construct_mapping(self, node, deep=False):
        # keys are names: keep their text (rcl does not type keys; 'n' or 'on' is not a bool here)
        out = {}
        for key_node, value_node in node.value:
            if not isinstance(key_node, yaml.ScalarNode):
                raise yaml.constructor.ConstructorError(None, None, 'a key must be a plain name',
                                                        key_node.start_mark)
            out[key_node.value] = self.construct_object(value_node, deep=deep)
        return out


def _construct_plain(loader, node):
    if node.value == '':
        raise yaml.constructor.ConstructorError(None, None, 'no value', node.start_mark)
    return rcl_scalar(node.value, quoted=False)


_Loader.add_constructor(_PLAIN, _construct_plain)
for _tag in ('bool', 'int', 'float', 'null', 'timestamp'):   # explicit !!int etc.: rcl ignores tags
    _Loader.add_constructor(f'tag:yaml.org,2002:{_tag}', _construct_plain)


def _flatten(prefix: str, d: dict, out: dict, where: str) -> None:
    for k, v in d.items():
        name = f'{prefix}{k}'
        if isinstance(v, dict):
            _flatten(name + '.', v, out, where)
        else:
            if isinstance(v, list):
                kinds = {type(x) for x in v}
                if len(kinds) > 1:
                    raise ParamError(f'{where}: {name}: array mixes types {sorted(t.__name__ for t in kinds)}')
            out[name] = v


def read_params_file(path: str | os.PathLike) -> dict[str, dict[str, Any]]:
    """Parse one params file into {node section: {param: value}}; refuse malformed ones naming the
    place at fault."""
    path = str(path)
    try:
        with open(path) as fh:
            doc = yaml.load(fh, Loader=_Loader)
    except OSError as exc:
        raise ParamError(f'params file {path}: {exc.strerror}') from None
    except yaml.YAMLError as exc:
        raise ParamError(f'params file {path}: malformed YAML: {exc}') from None
    if doc is None:
        return {}
    if not isinstance(doc, dict):
        raise ParamError(f'params file {path}: top level must map node names to sections')
    out: dict[str, dict[str, Any]] = {}
    for node, section in doc.items():
        node = str(node)
        if not isinstance(section, dict) or set(section) != {'ros__parameters'}:
            raise ParamError(f'params file {path}: section {node!r} must hold exactly one key '
                             f'"ros__parameters"')
        params = section['ros__parameters'] or {}
        if not isinstance(params, dict):
            raise ParamError(f'params file {path}: {node}.ros__parameters must be a mapping')
        flat: dict[str, Any] = {}
        _flatten('', params, flat, f'params file {path}: {node}')
        key = node.lstrip('/') if node not in ('/**', '/*', '**') else '/**'
        out.setdefault(key, {}).update(flat)
    return out


def layered_params(files: list[str | os.PathLike]) -> dict[str, dict[str, Any]]:
    """Values per node after layering ``files``: as rclpy does, sections apply in file order and
    document order, the last value wins, and ``/**`` applies to every node of the graph."""
    per_node: dict[str, dict[str, Any]] = {n: {} for n in NODE_GROUPS}
    for f in files:
        for node, vals in read_params_file(f).items():
            if node == '/**':
                for key in vals:
                    if key not in RCLPY_BUILTIN and any(key not in node_infos(n) for n in GRAPH_NODES):
                        raise ParamError(f'params file {f}: /** sets {key!r}, which not every node '
                                         f'has; put it under the node that has it')
                for n in GRAPH_NODES:
                    per_node[n].update(vals)
            elif node in NODE_GROUPS:
                per_node[node].update(vals)
            else:
                raise ParamError(f'params file {f}: section {node!r} names no node of the graph '
                                 f'({", ".join(NODE_GROUPS)})')
    return per_node


# --- where the config files are -----------------------------------------------------------------

def config_dir() -> Path:
    """The package's ``config/``: $EHCASCADE_CONFIG_DIR, the source tree, or the installed share."""
    env = os.environ.get('EHCASCADE_CONFIG_DIR')
    if env:
        return Path(env)
    src = Path(__file__).resolve().parents[2] / 'config'
    if (src / 'demo.yaml').is_file():
        return src
    try:
        from ament_index_python.packages import get_package_share_directory
        return Path(get_package_share_directory('ehcascade_ros')) / 'config'
    except Exception:  # noqa: BLE001 - any failure means "not installed the ROS way"
        pass
    raise FileNotFoundError('cannot find the ehcascade_ros config directory; set EHCASCADE_CONFIG_DIR')
