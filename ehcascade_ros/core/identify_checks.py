"""What ``identify`` checks before it reports an estimate (core/identify.py): each value inside
its parameter's range in the controllers' schema, the stages that could not be solved, and
whether the model's structure explains the recording at all (each equation's residual against
the floor the transducers' noise puts under it)."""

from __future__ import annotations

import math

from .identify import Estimate

#: the structure check's level: an equation whose residual's square sum exceeds this many times
#: the floor the transducers' noise alone puts under it (the noise estimated on the recording,
#: carried through the equation's filters) is said not to explain the recording. A right model
#: leaves that floor and a little more (the closed loop, the discretization): on the 20 plants of
#: the identification spread (seed 11) the ratio was 0.97-1.05 (chambers) and 0.89-1.17
#: (motion). Out of the model it grows with the square of the force or flow the model lacks (a
#: mass held a third low: 63; a specimen of 1e5 N/m not modelled: 1100). 2 is the in-model
#: worst with a margin of 6 times its spread above 1, and is crossed by a missing force of
#: about the transducers' own noise (an RMS equal to the floor's doubles the square sum).
STRUCTURE_LEVEL = 2.0
#: what each equation holds, for the warning's text
EQUATIONS = {
    'chambers': ('the chamber equations (the valve\'s orifice flows, the leakage, the oil\'s '
                 'compressibility, the spool of second order)',
                 'a flow the model lacks between the recorded current and the chambers: an '
                 'amplifier\'s lag, a spool overlap or dead band, a flow gain that differs by '
                 'direction, entrained air, external leakage'),
    'motion': ('the motion equation (the moving mass, the specimen\'s stiffness, the static '
               'load, the friction law)',
               'a force the model lacks: a specimen or a payload not modelled (a mass or a '
               'stiffness held at a wrong value), friction of another shape'),
}


def structure_warnings(ratios: dict[str, float], hold=(), level: float = STRUCTURE_LEVEL
                       ) -> list[dict]:
    """A warning for each equation whose residual ratio (its square sum over its noise floor,
    [1]) is above ``level``, naming the equation, the figure, the level and what may be
    missing; ``hold``: the parameters held at the controllers' values (a suspect, said so)."""
    out = []
    for eq, ratio in ratios.items():
        if not (ratio <= level):
            what, lack = EQUATIONS[eq]
            held = (f'; held at the controllers\' values: {", ".join(hold)} (estimate them '
                    f'instead)' if hold and eq == 'motion' else '')
            out.append(dict(
                equation=eq, figure=float(ratio), level=level,
                measure='residual square sum over the transducers\' noise floor [1]',
                text=f'{what}: the residual is {ratio:.3g} times the transducers\' noise floor '
                     f'(level {level:g} x): the model does not explain this recording, and its '
                     f'intervals are those of a wrong model. Suspect {lack}{held}'))
    return out


def schema(node: str):
    from .config import node_infos
    return node_infos(node)


def refused(name: str, node: str, value: float) -> str | None:
    """Why the ``node``'s schema refuses ``value`` for parameter ``name`` (its range: lo, hi,
    lo_open), or None if it takes it (or declares no such parameter)."""
    info = schema(node).get(name)
    if info is None:
        return None
    unit = f' {info.unit}' if info.unit else ''
    lo = '-inf' if info.lo is None else f'{info.lo:g}'
    hi = 'inf' if info.hi is None else f'{info.hi:g}'
    rng = f'{"(" if info.lo_open else "["}{lo}, {hi}]{unit}'
    ok = math.isfinite(value) and (info.lo is None or (value > info.lo if info.lo_open
                                                        else value >= info.lo)) \
        and (info.hi is None or value <= info.hi)
    if ok:
        return None
    return f'{name} = {value:.4g}{unit} is outside its range {rng} ({node}\'s schema)'


def check_ranges(est: dict[str, Estimate]) -> None:
    """Leave every identified estimate that its node's schema refuses unidentified, saying
    which parameter, its value and the range: the fit does not hold for this rig."""
    for name, e in est.items():
        if not e.identified:
            continue
        why = refused(name, e.node, e.value)
        if why is not None:
            e.identified = False
            e.reason = (why + ': the fit does not hold for this rig (a structure the model '
                        'lacks?); left out, the controller keeps its own')


def unsolved(names, node: str, what: str, exc: BaseException) -> dict[str, Estimate]:
    """The estimates of a stage whose numerics failed: not identified, the failure said."""
    info = schema(node)
    why = (f'{what} could not be solved on this recording ({type(exc).__name__}: {exc}): '
           f'the model does not fit it, or the signals are too short or corrupted')
    nan = math.nan
    return {n: Estimate(n, nan, nan, nan, info[n].unit if n in info else '', node, False, why)
            for n in names}
