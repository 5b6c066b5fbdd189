"""Supply and return lines between the hydraulic power supply and the valve, with gas-charged
accumulators: the paper's test rig, where 3.048 m SAE 100R2 hoses link the pump to a manifold with
supply and return accumulators, and another 3.048 m link the manifold to the servovalve.

Each hose is a chain of ``line_segments`` lumped segments (pi sections): a volume node with the
segment's compliance A·dx/beta_line, and a flow element with the fluid inertance rho·dx/A and the
laminar (Hagen-Poiseuille) resistance 128·mu·dx/(pi·d^4):

    dp_i/dt = (q_in - q_out + q_ext)/C_i(p_i)          dq_j/dt = (p_j - p_j+1 - R·q_j)/I

beta_line combines oil and hose wall in series (Korteweg): 1/beta_line = 1/beta_oil + 1/beta_wall,
so the wave speed is c = sqrt(beta_line/rho). Supply side: pump node -> hose 1 -> manifold node ->
hose 2 -> valve P port. Return side: valve T port -> hose 2 -> manifold node -> hose 1 -> tank (a
fixed back-pressure). The pump is a fixed-displacement source of ``pump_flow`` with a relief valve
that opens from ``relief_pressure`` and passes the full pump flow ``relief_override`` above it.
Accumulators (one on each side) sit at the manifold, or at the valve ports when close-coupled; each
is a polytropic gas volume, p·V_gas^n = p0·V0^n (absolute pressures), that adds the compliance
V_gas/(n·p) to its node while p exceeds the precharge (below it the bladder lies on its poppet).

Not modelled: frequency-dependent (unsteady) friction, accumulator neck inertance, cavitation in
the lines. The chain resolves the line modes up to about segments/4; the tests check the first ones
against c/4L and c/2L and the surge against Joukowsky.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from typing import NamedTuple

import numpy as np

from .kernel import kernel
from .spec import param


@dataclass(frozen=True)
class LineParams:
    supply_lines: bool = param(False, '', 'model the supply and return lines and accumulators '
                               '(false: constant p_S and p_R at the valve, the paper\'s simulation '
                               'assumption)', read_only=True)
    hose_length_pump: float = param(3.048, 'm', 'hose length pump/tank <-> manifold', lo=0.01,
                                    hi=100.0, source='paper', read_only=True)
    hose_length_valve: float = param(3.048, 'm', 'hose length manifold <-> valve', lo=0.01,
                                     hi=100.0, source='paper', read_only=True)
    hose_bore: float = param(0.019, 'm', 'hose inner diameter (SAE 100R2, 3/4 in)', lo=1e-3,
                             hi=0.2, source='estimate', read_only=True)
    line_segments: int = param(10, 'segments', 'lumped segments per hose', lo=1, hi=200,
                               read_only=True)
    fluid_density: float = param(870.0, 'kg/m^3', 'oil density', lo=500.0, hi=1500.0,
                                 source='estimate', read_only=True)
    fluid_viscosity: float = param(4.6e-5, 'm^2/s', 'oil kinematic viscosity (ISO VG 46 at 40 C)',
                                   lo=1e-7, hi=1e-2, source='estimate', read_only=True)
    oil_bulk_modulus: float = param(1.6e9, 'Pa', 'bulk modulus of the oil in the lines', lo=1e7,
                                    hi=1e10, source='estimate', read_only=True)
    hose_wall_bulk_modulus: float = param(0.6e9, 'Pa', 'effective bulk modulus of the hose wall '
                                          '(volumetric expansion of a wire-braided hose)', lo=1e7,
                                          hi=1e16, source='estimate', read_only=True)
    pump_flow: float = param(6.7e-4, 'm^3/s', 'pump delivery (40 L/min)', lo=1e-6, hi=1.0,
                             source='estimate', read_only=True)
    relief_pressure: float = param(21.0e6, 'Pa', 'relief valve cracking pressure (gauge)',
                                   lo=1e5, hi=1e8, source='paper', read_only=True)
    relief_override: float = param(0.5e6, 'Pa', 'pressure rise above cracking for full pump flow',
                                   lo=1e3, hi=1e7, source='estimate', read_only=True)
    pump_volume: float = param(5e-4, 'm^3', 'oil volume at the pump outlet (pump, filter)',
                               lo=1e-10, hi=1e4, source='estimate', read_only=True)
    port_volume: float = param(2e-5, 'm^3', 'oil volume at each valve port (manifold block)',
                               lo=1e-10, hi=1.0, source='estimate', read_only=True)
    tank_pressure: float = param(0.3e6, 'Pa', 'return back-pressure at the tank end (return filter, '
                                 'cooler), gauge', lo=0.0, hi=5e6, source='estimate', read_only=True)
    accumulator_location: str = param('manifold', '', 'where the accumulators sit: manifold (the '
                                      'paper\'s rig) or valve (close-coupled)',
                                      choices=('manifold', 'valve', 'none'), read_only=True)
    supply_accumulator_volume: float = param(1e-3, 'm^3', 'supply accumulator gas volume V0',
                                             lo=0.0, hi=1.0, source='estimate', read_only=True)
    supply_accumulator_precharge: float = param(14.0e6, 'Pa', 'supply accumulator precharge (gauge)',
                                                lo=0.0, hi=1e8, source='estimate', read_only=True)
    return_accumulator_volume: float = param(1e-3, 'm^3', 'return accumulator gas volume V0',
                                             lo=0.0, hi=1.0, source='estimate', read_only=True)
    return_accumulator_precharge: float = param(0.15e6, 'Pa', 'return accumulator precharge '
                                                '(gauge)', lo=0.0, hi=1e8, source='estimate',
                                                read_only=True)
    polytropic_index: float = param(1.4, '1', 'gas polytropic index n (1: isothermal, 1.4: '
                                    'adiabatic nitrogen)', lo=1.0, hi=1.7, source='estimate',
                                    read_only=True)

    def wave_speed(self) -> float:
        """c = sqrt(beta_line/rho) with the oil and wall compliances in series [m/s]."""
        b = 1.0 / (1.0 / self.oil_bulk_modulus + 1.0 / self.hose_wall_bulk_modulus)
        return math.sqrt(b / self.fluid_density)


@kernel
def accumulator_capacitance(p_gauge: float, V0: float, p0_gauge: float, n: float,
                            p_atm: float) -> float:
    """dV_oil/dp of a polytropic gas accumulator [m³/Pa]: V_gas/(n·p_abs) above the precharge."""
    pa = max(p_gauge + p_atm, 1.0)
    p0 = p0_gauge + p_atm
    vg = V0 * (p0 / pa) ** (1.0 / n)
    return vg / (n * pa) if pa > p0 else 0.0


class LineConstants(NamedTuple):
    """The line model's constants as :func:`lines_rhs` uses them (bound once)."""
    ns: int                  # supply nodes
    nr: int                  # return nodes
    Cs: np.ndarray           # node capacitances [m³/Pa]
    Cr: np.ndarray
    Is: np.ndarray           # flow element inertances [kg/m⁴]
    Rs: np.ndarray           # and laminar resistances [Pa·s/m³]
    Ir: np.ndarray
    Rr: np.ndarray
    acc_s: int               # node of the supply accumulator in the supply chain (-1: none)
    acc_r: int
    pump_flow: float
    relief_gain: float
    relief_pressure: float
    tank_pressure: float
    supply_accumulator_volume: float
    supply_accumulator_precharge: float
    return_accumulator_volume: float
    return_accumulator_precharge: float
    polytropic_index: float
    p_atm: float
    i_supply_port: int       # index of the valve P-port pressure in y
    i_return_port: int       # index of the valve T-port pressure in y


@kernel
def _with_accumulator(C, node: int, P, volume: float, precharge: float, n: float, p_atm: float):
    """Node capacitances C [m³/Pa] with an accumulator's gas capacitance added at ``node`` (at that
    node's pressure), or C itself when the line has none (node -1)."""
    if node < 0:
        return C
    C = C.copy()
    C[node] += accumulator_capacitance(P[node], volume, precharge, n, p_atm)
    return C


@kernel
def lines_rhs(L: LineConstants, y: np.ndarray, q_supply: float, q_return: float) -> np.ndarray:
    """dy/dt for the valve drawing q_supply from its P port and returning q_return to T;
    y = [supply node pressures, supply flows, return node pressures, return flows]."""
    ns, nr = L.ns, L.nr
    a = ns
    b = a + ns - 1
    c = b + nr
    Ps, Qs, Pr, Qr = y[0:a], y[a:b], y[b:c], y[c:c + nr]
    dy = np.empty_like(y)
    # supply: node balance (flows qs[j] go from node j to node j+1)
    net = np.zeros(ns)
    net[:-1] -= Qs
    net[1:] += Qs
    net[0] += L.pump_flow - L.relief_gain * max(0.0, Ps[0] - L.relief_pressure)
    net[-1] -= q_supply
    dy[0:a] = net / _with_accumulator(L.Cs, L.acc_s, Ps, L.supply_accumulator_volume,
                                      L.supply_accumulator_precharge, L.polytropic_index, L.p_atm)
    dy[a:b] = (Ps[:-1] - Ps[1:] - L.Rs * Qs) / L.Is
    # return: flows qr[j] from node j to node j+1, the last into the tank
    net = np.zeros(nr)
    net -= Qr
    net[1:] += Qr[:-1]
    net[0] += q_return
    dy[b:c] = net / _with_accumulator(L.Cr, L.acc_r, Pr, L.return_accumulator_volume,
                                      L.return_accumulator_precharge, L.polytropic_index, L.p_atm)
    downstream = np.empty(nr)
    downstream[:-1] = Pr[1:]
    downstream[-1] = L.tank_pressure
    dy[c:c + nr] = (Pr - downstream - L.Rr * Qr) / L.Ir
    return dy


class LineModel:
    """The supply and return circuits as one ODE: y = [supply node pressures, supply flows,
    return node pressures, return flows]; valve port pressures read from y, valve flows drive it."""

    def __init__(self, p: LineParams, p_atm: float = 101325.0):
        self.params = p
        self.p_atm = p_atm
        N = p.line_segments
        A = math.pi * p.hose_bore ** 2 / 4.0
        rho, mu = p.fluid_density, p.fluid_density * p.fluid_viscosity
        beta = 1.0 / (1.0 / p.oil_bulk_modulus + 1.0 / p.hose_wall_bulk_modulus)
        self.beta_line = beta

        def hose(L):
            dx = L / N
            return (A * dx / beta, rho * dx / A, 128.0 * mu * dx / (math.pi * p.hose_bore ** 4))
        c1, i1, r1 = hose(p.hose_length_pump)
        c2, i2, r2 = hose(p.hose_length_valve)
        # supply chain: pump, N-1 interior, manifold, N-1 interior, valve port  (2N+1 nodes)
        Cs = np.concatenate([[c1 / 2 + p.pump_volume / p.oil_bulk_modulus], np.full(N - 1, c1),
                             [c1 / 2 + c2 / 2], np.full(N - 1, c2),
                             [c2 / 2 + p.port_volume / p.oil_bulk_modulus]])
        # return chain: valve port, N-1 interior, manifold, N-1 interior; last flow into the tank
        Cr = np.concatenate([[c2 / 2 + p.port_volume / p.oil_bulk_modulus], np.full(N - 1, c2),
                             [c2 / 2 + c1 / 2], np.full(N - 1, c1)])
        self.Cs, self.Cr = Cs, Cr
        self.Is = np.concatenate([np.full(N, i1), np.full(N, i2)])
        self.Rs = np.concatenate([np.full(N, r1), np.full(N, r2)])
        self.Ir = np.concatenate([np.full(N, i2), np.full(N, i1)])
        self.Rr = np.concatenate([np.full(N, r2), np.full(N, r1)])
        self.ns, self.nr = len(Cs), len(Cr)
        self.i_manifold_s, self.i_manifold_r = N, N
        self.i_port_s, self.i_port_r = 2 * N, 0
        loc = p.accumulator_location
        self.acc_s = None if loc == 'none' or p.supply_accumulator_volume == 0 else (
            self.i_manifold_s if loc == 'manifold' else self.i_port_s)
        self.acc_r = None if loc == 'none' or p.return_accumulator_volume == 0 else (
            self.i_manifold_r if loc == 'manifold' else self.i_port_r)
        self.relief_gain = p.pump_flow / p.relief_override
        self.n_states = 2 * self.ns - 1 + 2 * self.nr
        # slices of y
        a = self.ns
        b = a + self.ns - 1
        c = b + self.nr
        self.sl = (slice(0, a), slice(a, b), slice(b, c), slice(c, c + self.nr))
        self.constants = LineConstants(
            self.ns, self.nr, Cs, Cr, self.Is, self.Rs, self.Ir, self.Rr,
            -1 if self.acc_s is None else self.acc_s, -1 if self.acc_r is None else self.acc_r,
            p.pump_flow, self.relief_gain, p.relief_pressure, p.tank_pressure,
            p.supply_accumulator_volume, p.supply_accumulator_precharge,
            p.return_accumulator_volume, p.return_accumulator_precharge, p.polytropic_index,
            p_atm, self.i_port_s, b + self.i_port_r)

    def initial_state(self) -> np.ndarray:
        """Steady state with no valve flow: the relief passes the pump flow, the lines at rest."""
        p = self.params
        y = np.zeros(self.n_states)
        ps, qs, pr, qr = self.sl
        y[ps] = p.relief_pressure + p.relief_override     # full pump flow through the relief
        y[pr] = p.tank_pressure
        return y

    def port_pressures(self, y: np.ndarray) -> tuple[float, float]:
        """Gauge pressures at the valve's P and T ports [Pa]."""
        ps, qs, pr, qr = self.sl
        return float(y[ps][self.i_port_s]), float(y[pr][self.i_port_r])

    def rhs(self, y: np.ndarray, q_supply: float, q_return: float) -> np.ndarray:
        """dy/dt for the valve drawing q_supply from its P port and returning q_return to T."""
        return lines_rhs(self.constants, y, q_supply, q_return)
