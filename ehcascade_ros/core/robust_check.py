"""Whether the sliding law's configured gain meets eq (18) for an uncertainty box, and what the
boundary layer would have to be for it at the force loop's bandwidth.

The sliding law (16) with K/Φ = k_o is the nominal law (11) while |S| < Φ, and eq (18)'s guarantee
(|S| reaches the layer and stays there, |F_p - F_pd| <= Φ) needs K >= K_min. At a given bandwidth
k_o the layer that allows K = K_min is Φ = K_min/k_o. That bound on the force error is worth
something only below the largest pressure force the actuator can produce, A_p·(p_S - p_R) (the
whole supply differential over the piston): a layer as wide as the force range bounds nothing the
actuator could do, so the guarantee is then out of reach at this k_o (:data:`ACTUATOR_FRACTION`).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

from .force_loop import ForceLoopParams
from .gain_design import Envelope, GainDesign, Uncertainty, design_sliding_gain
from .spec import param

#: the largest Φ that still bounds anything, as a fraction of A_p·(p_S - p_R): 1, the actuator's
#: whole pressure force (|F_p| never exceeds it, so a layer that wide admits every force error the
#: actuator can have). A stricter fraction is a requirement of the application, not of eq (18)
ACTUATOR_FRACTION = 1.0

#: the box's parameters: (Uncertainty field, design_gain option, identify's estimate name)
BOX = (('beta_e', 'beta_e', 'beta_e'), ('C_v', 'cv', 'C_v'), ('p_S', 'ps', 'p_S'),
       ('C_L', 'cl', 'C_L'))

DEFAULT_SOURCE = 'default estimate'


@dataclass(frozen=True)
class RobustCheckParams:
    eq18_bounds_from: str = param(
        '', '', 'identify --json file whose 95 % intervals give the uncertainty box eq (18) is '
        'checked against at start-up (the ± % of each identified parameter); empty: the default '
        'estimate (beta_e ±30 %, C_v ±10 %, p_S ±20 %, C_L ±100 %)', read_only=True)


def bounds_from(path) -> dict[str, float]:
    """The ± fraction of each identified parameter's 95 % interval (its wider side) in ``identify
    --json``'s file, by the :class:`.gain_design.Uncertainty` field."""
    est = json.loads(Path(path).read_text())['estimates']
    out = {}
    for name, _, ident in BOX:
        e = est.get(ident)
        if e is None or not e['identified'] or not e['value']:
            continue
        v = e['value']
        out[name] = max(e['high'] - v, v - e['low']) / abs(v)
    return out


def uncertainty_box(bounds_file: str | None = None, given: dict | None = None
                    ) -> tuple[Uncertainty, dict[str, str]]:
    """The box (± fractions) and each side's source: ``given`` (by field, fractions) wins, then
    what ``bounds_file`` identified, then the default estimate (:class:`.Uncertainty`'s)."""
    ident = bounds_from(bounds_file) if bounds_file else {}
    given = given or {}
    values, sources = {}, {}
    for name, _, _ in BOX:
        if given.get(name) is not None:
            values[name], sources[name] = given[name], 'given'
        elif name in ident:
            values[name], sources[name] = ident[name], f'identified, {bounds_file}'
        else:
            values[name], sources[name] = getattr(Uncertainty(), name), DEFAULT_SOURCE
    return Uncertainty(**values), sources


@dataclass(frozen=True)
class Eq18Check:
    K: float                  # N/s, the configured sliding gain
    k_o: float                # 1/s, the force loop's bandwidth
    phi: float                # N, the configured boundary layer
    K_min: float              # N/s, eq (18)
    phi_needed: float         # N, K_min/k_o
    actuator_force: float     # N, A_p·(p_S - p_R)
    box: Uncertainty
    sources: dict = field(default_factory=dict)
    design: GainDesign | None = None
    envelope: Envelope = Envelope()
    pressure_span: float = 21.0e6   # Pa, p_S - p_R the envelope's |p_L| is a fraction of

    @property
    def met(self) -> bool:
        return self.K >= self.K_min

    @property
    def reachable(self) -> bool:
        """Φ = K_min/k_o within what the actuator can give (:data:`ACTUATOR_FRACTION`)."""
        return self.phi_needed < ACTUATOR_FRACTION * self.actuator_force

    def box_text(self) -> str:
        return ', '.join(f'{name} ±{100.0 * getattr(self.box, name):.3g} %'
                         + (f' ({self.sources[name]})' if name in self.sources else '')
                         for name, _, _ in BOX)

    def envelope_text(self) -> str:
        e = self.envelope
        p_L = e.max_load_pressure * self.pressure_span / 1e6
        return (f'|v_p| <= {e.max_velocity:.3g} m/s, |p_L| <= {p_L:.3g} MPa, |dF_pd/dt| <= '
                f'{e.max_dF_pd:.3g} N/s' + (f', velocity error {e.velocity_error:.3g} m/s'
                                            if e.velocity_error > 0.0 else ''))

    @property
    def status(self) -> str:
        """The verdict in a word or three: met, not met (reachable), not met (out of reach)."""
        return 'met' if self.met else ('not met (reachable)' if self.reachable
                                       else 'not met (out of reach)')

    def verdict(self) -> str:
        head = (f'eq (18) {"met" if self.met else "NOT met"}: K {self.K:.4g} N/s '
                f'{">=" if self.met else "<"} K_min {self.K_min:.4g} N/s on the box {self.box_text()} '
                f'over {self.envelope_text()}')
        need = (f'; K = K_min at k_o {self.k_o:.4g} 1/s needs Φ {self.phi_needed:.4g} N '
                f'(configured {self.phi:.4g} N) against the actuator\'s A_p·(p_S - p_R) '
                f'{self.actuator_force:.4g} N')
        if self.met:
            return head + need
        if self.reachable:
            return head + need + f': reachable, with phi {self.phi_needed:.4g} N and K = k_o·phi'
        return (head + need + ': out of reach, a layer wider than the whole pressure force '
                f'bounds nothing; inside its layer the sliding law is the linear law (11) with '
                f'gain K/Φ = {self.K / self.phi:.4g} 1/s, without the paper\'s guarantee')


def check_eq18(params: ForceLoopParams, box: Uncertainty = Uncertainty(),
               env: Envelope = Envelope(), sources: dict | None = None) -> Eq18Check:
    """Eq (18) for the force loop ``params`` (its K, Φ, k_o and its model estimates) over the
    uncertainty ``box`` and the operating envelope ``env``."""
    d = design_sliding_gain(params, box, env)
    return Eq18Check(K=params.K, k_o=params.k_o, phi=params.phi, K_min=d.K_min,
                     phi_needed=d.K_min / params.k_o if params.k_o > 0.0 else float('inf'),
                     actuator_force=params.A_p * (params.p_S - params.p_R), box=box,
                     sources=dict(sources or {}), design=d, envelope=env,
                     pressure_span=params.p_S - params.p_R)


def startup_check(params: ForceLoopParams, check: RobustCheckParams) -> Eq18Check | None:
    """What the force loop checks when it starts: eq (18) for its configured sliding law on the box
    ``check.eq18_bounds_from`` gives (the default estimate without one), over the default
    operating envelope; None in nominal mode (eq 11 has no K to check). Raises OSError,
    ValueError or KeyError for a bounds file that cannot be read."""
    if params.mode != 'sliding':
        return None
    box, sources = uncertainty_box(check.eq18_bounds_from or None)
    return check_eq18(params, box, Envelope(), sources)
