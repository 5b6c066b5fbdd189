"""Hardware components: the rig as the control cycle sees it, behind ros2_control's seam.

A component is configured with its parameters, activated, then read (the sensors' sample of this
tick, a :class:`.sensors.Measurement`) and written (the valve current for the coming period) once
a tick, and deactivated to a safe valve state. :class:`SimulatedRig` is the plant, its sensors and
its lines (eqs 1-7), one control period per write.
"""

from __future__ import annotations

from .lines import LineParams
from .plant import Plant
from .rig import PlantParams, SensorParams
from .sensors import Measurement, Sensors


class Hardware:
    """The interface: what a component for a rig implements."""

    #: the reason the hardware cannot go on (a lost link, a fault it reports); None while healthy
    error: str | None = None

    def activate(self) -> None:
        """Start exchanging samples (the valve enabled)."""

    def read(self) -> Measurement:
        raise NotImplementedError

    def write(self, current: float) -> None:
        raise NotImplementedError

    def deactivate(self) -> None:
        """Valve to null; no more commands."""


class SimulatedRig(Hardware):
    """The simulated actuator, its sensors and lines: ``write`` moves it on one control period."""

    def __init__(self, plant: PlantParams, sensors: SensorParams, lines: LineParams,
                 period: float):
        self.plant = Plant(plant, period, lines=lines)
        self.supply_sensor = lines.supply_lines or sensors.supply_transducer
        self.sensors = Sensors(sensors, period, plant.p_atm)

    def read(self) -> Measurement:
        pl = self.plant
        return self.sensors.read(pl.state, pl.supply_port_pressure() if self.supply_sensor else None)

    def write(self, current: float) -> None:
        self.plant.advance(current)

    def deactivate(self) -> None:
        pass        # the simulated valve takes 0 A from the cycle once tripped or stopped
