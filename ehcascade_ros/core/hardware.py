"""Hardware components: the rig as the control cycle sees it, behind ros2_control's seam.

A component is one class (:class:`Hardware`): configured with a :class:`HardwareInfo`, activated,
then read (the sensors' sample of this tick, a :class:`.sensors.Measurement`) and written (the
valve current) once a tick, and deactivated (or put in error) to a safe valve state. Components
are loaded by name (:func:`load_hardware`): an entry point of group ``ehcascade_ros.hardware``
(pluginlib's convention, so one can live in another distribution) or ``module:Class``.
:class:`SimulatedRig`, ``sim``, is the plant, its sensors and its lines (eqs 1-7).
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass, field
from importlib import metadata
from typing import Mapping

from .lines import LineParams
from .plant import Plant
from .rig import PlantParams, SensorParams
from .sensors import Measurement, Sensors
from .spec import ParamError

#: the entry-point group components are registered under
ENTRY_POINT_GROUP = 'ehcascade_ros.hardware'
#: the package's own components (setup.py registers them; these stand in where the package
#: runs from a source tree, with no installed entry points)
BUILT_IN = {'sim': 'ehcascade_ros.core.hardware:SimulatedRig',
            'udp': 'ehcascade_ros.hardware.udp:UdpRig'}


class HardwareError(RuntimeError):
    """The hardware cannot go on (a lost link, a fault it reports): the cycle trips on it."""


@dataclass(frozen=True)
class HardwareInfo:
    """What a component is configured with (ros2_control's HardwareInfo)."""
    name: str                                  # the name it was loaded by
    rate: float                                # control rate [Hz]
    lockstep: bool                             # simulated time (True) or the wall clock
    parameters: Mapping[str, str] = field(default_factory=dict)   # hardware_parameters
    # the simulated rig's description (the plant node's parameter groups); a component for a
    # real rig may ignore them
    plant: PlantParams = field(default_factory=PlantParams)
    sensors: SensorParams = field(default_factory=SensorParams)
    lines: LineParams = field(default_factory=LineParams)

    @property
    def period(self) -> float:
        return 1.0 / self.rate

    def parameter(self, name: str, default=None, kind=str):
        """A hardware parameter converted by ``kind``; a clear error naming it if it does not
        convert, or if it is missing with no default."""
        if name not in self.parameters:
            if default is None:
                raise ParamError(f'hardware {self.name!r}: hardware_parameters needs {name}:=...')
            return default
        text = self.parameters[name]
        try:
            return kind(text)
        except (TypeError, ValueError) as exc:
            raise ParamError(f'hardware {self.name!r}: hardware parameter {name}:={text!r} is not '
                             f'a {getattr(kind, "__name__", kind)} ({exc})') from None


class Hardware:
    """The interface: what a component for a rig implements (``read`` and ``write`` at least).

    Life cycle (ros2_control's, driven by the plant node's lifecycle transitions):
    ``configure(info)`` once, ``activate()`` before the first sample, then each tick ``read()``
    and ``write(current)``; ``deactivate()`` puts the valve to null (a later ``activate()``
    resumes), ``cleanup()`` releases what ``configure`` opened; ``on_error(reason)`` when the
    cycle trips or the component raised :class:`HardwareError` (valve to null; the cycle goes
    on reading where it can)."""

    #: ticks from a write to the period it acts over: 0, the current written at tick k acts over
    #: the period from tick k (a simulation, advanced by the write); 1, from the next tick (a rig
    #: whose output is updated at its next sample: the command delay covers it)
    lead: int = 0
    #: the hardware's clock paces the cycle: ``read()`` waits for its next sample, and a
    #: measurement carries its ``tick``
    paced: bool = False
    #: a supply-port transducer is fitted (its reading in ``Measurement.p_s_abs``)
    supply_sensor: bool = False

    def configure(self, info: HardwareInfo) -> None:
        """Take the parameters, open the link (``cleanup`` closes it)."""
        self.info = info

    def activate(self) -> None:
        """Start exchanging samples (the valve enabled)."""

    def read(self) -> Measurement:
        raise NotImplementedError

    def write(self, current: float) -> None:
        raise NotImplementedError

    def deactivate(self) -> None:
        """Valve to null; no more commands until ``activate`` again."""

    def cleanup(self) -> None:
        """Release what ``configure`` opened (after ``deactivate``)."""

    def on_error(self, reason: str) -> None:
        """Valve to null at once (default: a last write of 0 A, where the link still takes it)."""
        try:
            self.write(0.0)
        except Exception:      # noqa: BLE001 - the link may be what failed
            pass

    def truth(self) -> tuple[float, float] | None:
        """A simulation's true piston position [m] and velocity [m/s] (reports only: no
        controller sees them); None on a real rig."""
        return None

    def counters(self) -> dict:
        """Counts for /diagnostics (and the recording): name -> number."""
        return {}

    def reconfigure(self, info: HardwareInfo) -> None:
        """A live change of the rig's description (a simulation's ``ros2 param set``)."""


class SimulatedRig(Hardware):
    """The simulated actuator, its sensors and lines: ``write`` moves it on one control period."""

    def __init__(self, plant: PlantParams | None = None, sensors: SensorParams | None = None,
                 lines: LineParams | None = None, period: float | None = None):
        if period is not None:
            self.configure(HardwareInfo('sim', 1.0 / period, True, {}, plant or PlantParams(),
                                        sensors or SensorParams(), lines or LineParams()))

    def configure(self, info: HardwareInfo) -> None:
        super().configure(info)
        if info.parameters:
            raise ParamError(f'hardware {info.name!r} (the simulated rig) takes no '
                             f'hardware_parameters (got {", ".join(info.parameters)}); its rig '
                             f'is the plant parameters')
        self.plant = Plant(info.plant, info.period, lines=info.lines)
        self.supply_sensor = info.lines.supply_lines or info.sensors.supply_transducer
        self.sensors = Sensors(info.sensors, info.period, info.plant.p_atm)

    def read(self) -> Measurement:
        pl = self.plant
        return self.sensors.read(pl.state, pl.supply_port_pressure() if self.supply_sensor else None)

    def write(self, current: float) -> None:
        self.plant.advance(current)

    def deactivate(self) -> None:
        pass        # the simulated valve takes 0 A from the cycle once tripped or stopped

    def on_error(self, reason: str) -> None:
        pass        # (the write that follows gives 0 A: a write here would advance the plant)

    def truth(self) -> tuple[float, float]:
        st = self.plant.state
        return st.x, st.v

    def counters(self) -> dict:
        pl = self.plant
        return dict(end_stop_hits=pl.end_stop_hits, current_clips=pl.current_clips,
                    cavitation_floors=pl.cavitation_floors)

    def reconfigure(self, info: HardwareInfo) -> None:
        self.plant.set_params(info.plant)


def parse_hardware_parameters(entries) -> dict[str, str]:
    """``name:=value`` strings (ros2_control's hardware parameters) to a dict (``none``: none);
    a clear error naming an entry that is not one."""
    out = {}
    for e in [e for e in entries if e != 'none']:
        name, sep, value = str(e).partition(':=')
        if not sep or not name.strip():
            raise ParamError(f'hardware_parameters: {e!r} is not name:=value')
        if name.strip() in out:
            raise ParamError(f'hardware_parameters: {name.strip()} given twice')
        out[name.strip()] = value.strip()
    return out


def available_hardware() -> list[str]:
    """The component names registered as entry points."""
    return sorted({ep.name for ep in metadata.entry_points(group=ENTRY_POINT_GROUP)} |
                  set(BUILT_IN))


def load_hardware(name: str) -> type:
    """The component class named ``name``: an entry point of :data:`ENTRY_POINT_GROUP`, or
    ``package.module:Class``; a clear error naming what is not there."""
    if ':' in name:
        module, _, attr = name.partition(':')
        try:
            obj = importlib.import_module(module)
        except ImportError as exc:
            raise ParamError(f'hardware {name!r}: cannot import {module} ({exc})') from None
        for part in attr.split('.'):
            obj = getattr(obj, part, None)
            if obj is None:
                raise ParamError(f'hardware {name!r}: {module} has no {attr}')
    else:
        eps = [ep for ep in metadata.entry_points(group=ENTRY_POINT_GROUP) if ep.name == name]
        if not eps and name in BUILT_IN:
            return load_hardware(BUILT_IN[name])
        if not eps:
            raise ParamError(f'hardware {name!r}: no such component (entry points of group '
                             f'{ENTRY_POINT_GROUP}: {", ".join(available_hardware()) or "none"}; '
                             f'or give package.module:Class)')
        try:
            obj = eps[0].load()
        except Exception as exc:   # noqa: BLE001 - a broken plugin, named
            raise ParamError(f'hardware {name!r}: loading {eps[0].value} failed: '
                             f'{exc.__class__.__name__}: {exc}') from None
    if not isinstance(obj, type) or not all(callable(getattr(obj, m, None))
                                            for m in ('read', 'write')):
        raise ParamError(f'hardware {name!r}: {obj!r} is not a component class (one with read '
                         f'and write; see ehcascade_ros.core.hardware.Hardware)')
    return obj


def make_hardware(info: HardwareInfo) -> Hardware:
    """Load, instantiate and configure the component ``info.name``."""
    hw = load_hardware(info.name)()
    if not hasattr(hw, 'configure'):
        raise ParamError(f'hardware {info.name!r}: no configure(info)')
    hw.configure(info)
    for attr, default in (('lead', 0), ('paced', False), ('supply_sensor', False)):
        if not hasattr(hw, attr):
            setattr(hw, attr, default)
    if hw.lead not in (0, 1):
        raise ParamError(f'hardware {info.name!r}: lead {hw.lead} (0 or 1 tick)')
    return hw

