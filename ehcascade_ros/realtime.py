"""Real-time scheduling for the calling thread where the OS grants it (no ROS): SCHED_FIFO and one
CPU, as the composed rig's cycle and the hil server ask for them."""

from __future__ import annotations

import os
import threading


def grant_realtime(priority: int = 80, cpu: str = 'last') -> str:
    """SCHED_FIFO at ``priority`` and the ``cpu`` ('last' or 'first' of the process's CPUs) for
    the calling thread, each where the OS allows; returns what it got, in words."""
    got = []
    tid = threading.get_native_id()
    try:
        os.sched_setscheduler(tid, os.SCHED_FIFO, os.sched_param(priority))
        got.append(f'SCHED_FIFO priority {priority}')
    except (OSError, AttributeError) as exc:
        got.append(f'no SCHED_FIFO ({exc.__class__.__name__}: {exc}); normal scheduling')
    try:
        cpus = sorted(os.sched_getaffinity(0))
        if len(cpus) > 1:
            pick = cpus[-1] if cpu == 'last' else cpus[0]
            os.sched_setaffinity(tid, {pick})
            got.append(f'CPU {pick} of {len(cpus)}')
    except (OSError, AttributeError) as exc:
        got.append(f'no CPU affinity ({exc})')
    return ', '.join(got)
