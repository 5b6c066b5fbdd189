"""What every node of the graph shares, one module a concern (this one gathers them):

- :mod:`.wiring`: topic names, QoS, publishers and subscriptions from the registry, stamps;
- :mod:`.params`: parameters declared from the core's schema, validated on set, applied at a tick;
- :mod:`.managed`: the lifecycle node's transitions onto hooks;
- :mod:`.loop`: the control loops' base (sample synchronization by stamp, counters);
- :mod:`.process`: init, the executor loop, the stop that loses nothing, the DDS profile.

Nothing numerical happens in any of them; that is the core's job.
"""

from __future__ import annotations

from .wiring import (  # noqa: F401
    LVDT, PRESSURE_B, PRESSURE_T, PRESSURE_S, REFERENCE, DESIRED_FORCE, CURRENT, FORCE_STATE,
    POSITION_STATE, VALVE_COMMAND, TRUTH, COMPLETE, START, CLOCK, DIAGNOSTICS, SAMPLE_DEPTH,
    SAMPLE_QOS, LATCHED_QOS, DIAG_QOS, MONITOR_QOS, LOG_QOS, QOS, qos_of, topic_name,
    publisher, subscription, DIAGNOSTICS_PERIOD, worth_logging, to_time, stamp_ns)
from .params import (  # noqa: F401
    _ROS_TYPE, descriptor, _value, ParamNode, _fmt)
from .managed import (  # noqa: F401
    Refused, ManagedNode)
from .loop import (  # noqa: F401
    SampleSync, LoopNode, _common_params)
from .process import (  # noqa: F401
    _SIGINT_COUNT, _on_sigint, running, DRAIN_QUIET, DRAIN_MAX, _drain, use_dds_profile,
    run_nodes, ACK_WAIT, wait_acknowledged, run_node)

__all__ = [
    'LVDT', 'PRESSURE_B', 'PRESSURE_T', 'PRESSURE_S', 'REFERENCE', 'DESIRED_FORCE', 'CURRENT',
    'FORCE_STATE', 'POSITION_STATE', 'VALVE_COMMAND', 'TRUTH', 'COMPLETE', 'START', 'CLOCK',
    'DIAGNOSTICS', 'SAMPLE_DEPTH', 'SAMPLE_QOS', 'LATCHED_QOS', 'DIAG_QOS', 'MONITOR_QOS',
    'LOG_QOS', 'QOS', 'qos_of', 'topic_name', 'publisher', 'subscription',
    'DIAGNOSTICS_PERIOD', 'worth_logging', 'to_time', 'stamp_ns', '_ROS_TYPE', 'descriptor',
    '_value', 'ParamNode', '_fmt', 'Refused', 'ManagedNode', 'SampleSync', 'LoopNode',
    '_common_params', '_SIGINT_COUNT', '_on_sigint', 'running', 'DRAIN_QUIET', 'DRAIN_MAX',
    '_drain', 'use_dds_profile', 'run_nodes', 'ACK_WAIT', 'wait_acknowledged', 'run_node']
