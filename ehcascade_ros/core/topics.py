"""The graph's topics and nodes, written once (no ROS import): each topic's name, message type, QoS,
whether one message goes out a control sample and whether the run's clock stamps it. The nodes,
the recorder, rig_io, the graph runner, the viewer, replay and the recording's reader take them
from here; the manual's topic table describes them (doc/nodes.md#topics).
"""

from __future__ import annotations

from dataclasses import dataclass

#: QoS kinds (the profiles: nodes/common.py): ``sample`` reliable, keep-last 1000, volatile;
#: ``latched`` reliable, keep-last 1, transient local; ``status`` reliable, keep-last 10 (the
#: ROS default: diagnostics, parameter events); ``log`` rcl's /rosout: reliable, keep-last 1000,
#: transient local
QOS_KINDS = ('sample', 'latched', 'status', 'log')

#: the graph's control nodes (the parameter schema's order)
CONTROL_NODES = ('plant', 'reference', 'position_loop', 'force_loop')
#: the nodes with parameters from the params files
PARAMETER_NODES = CONTROL_NODES + ('recorder',)
#: the control nodes of the cascade and of the PIDF graph, in the order they are started
NODES_CASCADE = ('reference', 'position_loop', 'force_loop', 'plant')
NODES_PIDF = tuple(n for n in NODES_CASCADE if n != 'force_loop')


@dataclass(frozen=True)
class Topic:
    name: str                   # relative name (a namespace or a remap moves it), or absolute
    type: str                   # message type, pkg/msg/Name
    qos: str                    # one of QOS_KINDS
    per_sample: bool = False    # one message a control sample, stamped with the sample's stamp
    run_clock: bool = False     # stamped by the run's clock: a recording logs it at its stamp
    recorded: bool = True       # among the recorder's default topics
    node: str = ''              # a node's private topic (its ~/name), or ''

    @property
    def path(self) -> str:
        """The absolute name in the root namespace."""
        if self.node:
            return f'/{self.node}/{self.name}'
        return self.name if self.name.startswith('/') else '/' + self.name

    @property
    def private_name(self) -> str:
        """The name its node publishes it by (``~/name``)."""
        return '~/' + self.name


def _sample(name: str, type_: str) -> Topic:
    return Topic(name, type_, 'sample', per_sample=True, run_clock=True)


JOINT_STATE = 'sensor_msgs/msg/JointState'
FLUID_PRESSURE = 'sensor_msgs/msg/FluidPressure'
DIAGNOSTIC_ARRAY = 'diagnostic_msgs/msg/DiagnosticArray'
PARAMETER_EVENT = 'rcl_interfaces/msg/ParameterEvent'

# name 'piston', position [m] (the LVDT); velocity [m/s] only with an ideal velocity sensor
LVDT = _sample('lvdt', JOINT_STATE)
PRESSURE_B = _sample('pressure/bottom', FLUID_PRESSURE)    # absolute [Pa]
PRESSURE_T = _sample('pressure/top', FLUID_PRESSURE)       # absolute [Pa]
PRESSURE_S = _sample('pressure/supply', FLUID_PRESSURE)    # absolute [Pa], the valve's P port
REFERENCE = _sample('reference', 'trajectory_msgs/msg/JointTrajectory')   # one point a sample
# x F_pd [N], y dF_pd/dt [N/s], z the model's acceleration [m/s²]
DESIRED_FORCE = _sample('desired_force', 'geometry_msgs/msg/Vector3Stamped')
CURRENT = _sample('servovalve_current', JOINT_STATE)       # name 'servovalve', effort [A]
FORCE_STATE = _sample('force_loop/state', JOINT_STATE)     # named values in position
POSITION_STATE = _sample('position_loop/state', JOINT_STATE)
# name 'servovalve', effort [A]: what the valve was given over the period from the sample of its
# stamp (after the delay line, a hold and the interlock)
VALVE_COMMAND = _sample('plant/valve_command', JOINT_STATE)
# name 'piston': a simulation's true position [m] and velocity [m/s], for reports only
TRUTH = _sample('plant/truth', JOINT_STATE)
CLOCK = Topic('/clock', 'rosgraph_msgs/msg/Clock', 'sample', run_clock=True)
START = Topic('scenario_start', 'std_msgs/msg/Header', 'latched', run_clock=True)  # sample 0
COMPLETE = Topic('scenario_complete', 'std_msgs/msg/Bool', 'latched')
DIAGNOSTICS = Topic('/diagnostics', DIAGNOSTIC_ARRAY, 'status')
INTERLOCK = Topic('interlock', DIAGNOSTIC_ARRAY, 'latched', node='plant')
# the managed nodes' lifecycle transitions (rcl's ~/transition_event): recorded, so a recording
# says when the plant was activated, held and resumed, and when the recorder recorded
TRANSITION_EVENT = 'lifecycle_msgs/msg/TransitionEvent'
PLANT_TRANSITIONS = Topic('transition_event', TRANSITION_EVENT, 'status', node='plant')
RECORDER_TRANSITIONS = Topic('transition_event', TRANSITION_EVENT, 'status', node='recorder')
PARAMETER_EVENTS = Topic('/parameter_events', PARAMETER_EVENT, 'status')
ROSOUT = Topic('/rosout', 'rcl_interfaces/msg/Log', 'log')


def applied_parameters(node: str) -> Topic:
    """A node's ``~/applied_parameters``: the parameter changes it applied, at the sample it
    applied them (stamped by the run's clock)."""
    return Topic('applied_parameters', PARAMETER_EVENT, 'sample', run_clock=True, node=node)


APPLIED_PARAMETERS = tuple(applied_parameters(n) for n in CONTROL_NODES)

#: one message a control sample each, in the order of a recorded row
SAMPLE_TOPICS = (LVDT, PRESSURE_B, PRESSURE_T, PRESSURE_S, REFERENCE, DESIRED_FORCE, CURRENT,
                 FORCE_STATE, POSITION_STATE, TRUTH, VALVE_COMMAND)
#: every topic of the graph
TOPICS = (CLOCK,) + SAMPLE_TOPICS + (START, COMPLETE, DIAGNOSTICS) + APPLIED_PARAMETERS + (
    PARAMETER_EVENTS, ROSOUT, INTERLOCK, PLANT_TRANSITIONS, RECORDER_TRANSITIONS)
BY_PATH = {t.path: t for t in TOPICS}
#: the cascade graph's control path: what the recorder waits to have publishers before it says
#: it is ready (controllers/pidf.yaml names the PIDF graph's)
CASCADE_PATH = (LVDT, PRESSURE_B, PRESSURE_T, REFERENCE, DESIRED_FORCE, CURRENT, FORCE_STATE,
                POSITION_STATE)


def qos_kind(path: str, default: str = 'sample') -> str:
    """The QoS kind of a topic of the graph by its absolute name (``default`` for another's)."""
    t = BY_PATH.get(path)
    return t.qos if t is not None else default


def message_class(type_name: str):
    """The Python class of a message type named ``pkg/msg/Name`` (imported on first use; a
    ValueError for a name of another form, ImportError or AttributeError if not installed)."""
    import importlib
    pkg, kind, name = type_name.split('/') if type_name.count('/') == 2 else ('', '', '')
    if kind != 'msg' or not pkg or not name:
        raise ValueError(f'{type_name!r} is not a message type name (pkg/msg/Name)')
    return getattr(importlib.import_module(f'{pkg}.msg'), name)
