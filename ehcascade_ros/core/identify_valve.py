"""The valve's structure where one C_v does not explain the chamber equations: C_v by direction
(``flow_gain_asymmetry``) and the spool's overlap (``spool_overlap``), each fitted again with the
chamber equations of :mod:`.identify` and kept only where it explains the residual the structure
check found (:mod:`.identify_checks`); the identification's manual page says how and what it
measured.
"""

from __future__ import annotations

import math

import numpy as np
from scipy import optimize

from .identify import (NUMERICAL, Z95, ChamberRows, Estimate, corrected_ls, identify_hydraulics,
                       residual_ratio, widen)

#: the overlap's search [A]: 0 to this share of the rated current (the rig sheet's servovalves
#: 0-5 %, with a margin)
OVERLAP_SEARCH = 0.1


def overlap(signals, known, st, narrow, hyd, ratios):
    """The chamber equations with a spool overlap u [A] (the opening's dead band), where the
    residual is still above the structure level: u by a bounded search of the residual's ratio
    to its floor at the spool found (its interval from the ratio's curvature, the rows taken as
    independent: a lower bound on its width), then the spool searched again with it; kept where
    the ratio falls by half at least. Returns (the hydraulics' estimates, a note)."""
    split = 'flow_gain_asymmetry' in hyd
    f, z = hyd['valve_frequency'].value, hyd['valve_damping'].value
    try:
        rows = [ChamberRows(s, known, st) for s in signals]
        noise_ss = sum(rw.noise_ss for rw in rows)

        def ratio(lap):
            parts = [rw.matrix(f, z, split, lap) for rw in rows]
            X, y = np.vstack([q[0] for q in parts]), np.concatenate([q[1] for q in parts])
            theta, _ = corrected_ls(X, y, noise_ss)
            return residual_ratio(y - X @ theta, theta, noise_ss, rows)
        top = OVERLAP_SEARCH * known.rated_current
        u = float(optimize.minimize_scalar(ratio, bounds=(0.0, top), method='bounded',
                                           options=dict(xatol=1e-7)).x)
        d = 0.02 * u if u > 0.0 else 1e-6
        curv = (ratio(u + d) - 2.0 * ratio(u) + ratio(max(u - d, 0.0))) / (d * d)
        n = sum(rw.n_rows for rw in rows)
        sd = math.sqrt(2.0 * ratio(u) / (n * curv)) if curv > 0.0 else math.inf
        two, _, _, r2 = identify_hydraulics(signals, known, st, (f, z), split, u)
        if st.model_error:
            spool = (two['valve_frequency'].value, two['valve_damping'].value)
            widen(two, identify_hydraulics(signals, known, narrow, spool, split, u)[0])
    except NUMERICAL as exc:
        return hyd, f'the spool overlap could not be solved ({exc})'
    if not (r2 < 0.5 * ratios["chambers"] and u > 1e-3 * known.rated_current):
        return hyd, (f'a spool overlap does not explain the chambers\' residual (best {u * 1e3:.3g}'
                     f' mA: {r2:.3g} x its floor against {ratios["chambers"]:.3g})')
    ir = known.rated_current
    two['spool_overlap'] = Estimate('spool_overlap', u / ir, (u - Z95 * sd) / ir,
                                    (u + Z95 * sd) / ir, '1', 'force_loop')
    note = (f'a spool overlap identified: {u * 1e3:.3g} mA ({u / ir:.2%} of the rated '
            f'current); the chambers\' residual fell from {ratios["chambers"]:.3g} to {r2:.3g} '
            f'x its floor')
    ratios['chambers'] = r2
    return two, note


def by_direction(signals, known, st, narrow, hyd, ratios):
    """The chamber equations again with C_v by direction, where the one-C_v model leaves the
    residual above the structure level: kept (C_v the directions' mean, a = flow_gain_asymmetry)
    where a's 95 % interval excludes 0 and the residual's ratio to its floor falls. Returns (the
    hydraulics' estimates, a note saying which and why)."""
    try:
        two, _, _, ratio = identify_hydraulics(signals, known, st, split=True)
        if st.model_error:
            spool = (two['valve_frequency'].value, two['valve_damping'].value)
            widen(two, identify_hydraulics(signals, known, narrow, spool, split=True)[0])
    except NUMERICAL as exc:
        return hyd, f'the flow gain by direction could not be solved ({exc})'
    a = two['flow_gain_asymmetry']
    if not (a.low > 0.0 or a.high < 0.0) or not ratio < ratios["chambers"]:
        return hyd, (f'the flow gain by direction does not explain the chambers\' residual '
                     f'(a = {a.value:+.4f} [{a.low:+.4f}, {a.high:+.4f}], residual '
                     f'{ratio:.3g} x its floor against {ratios["chambers"]:.3g}): one C_v kept')
    note = (f'the flow gain by direction identified: C_v*(1 {a.value:+.4f}) extending, '
            f'C_v*(1 {-a.value:+.4f}) retracting; the chambers\' residual fell from '
            f'{ratios["chambers"]:.3g} to {ratio:.3g} x its floor')
    ratios['chambers'] = ratio
    return two, note
