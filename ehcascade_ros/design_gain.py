"""Smallest sliding gain K admissible by eq (18) for a scenario, from ± % bounds on the rig's parameters.

    design_gain [--params-file F ...] [--beta-e 30] [--cv 10] [--ps 20] [--cl 100]
                [--velocity-error 0] [--eta 1e4] [--margin 1.2]

The operating envelope (stroke, peak |v_p|, |p_L|, |Ḟ_pd|) is measured by running the scenario once
in-process with the configured controller, then inflated by ``--margin``; the uncertainty box is
given in percent of the controller's estimates. It prints each term of eq (18) and whether the
configured K satisfies it.

    design_gain --adaptive [--params-file F ...]

designs adaptive_robust's own gains for a gain set from the nominal model instead (layer the
scenario, the gain set and controllers/adaptive_robust.yaml): the boundary layer Φ that gives the
inner loop a gain margin of 1 + the ±beta_e bound (core.gain_design.boundary_layer_for_margin) and
the adaptation gains at that Φ (core.gain_design.adaptation_gains); gains/*_adaptive.yaml hold
what it prints.
"""

from __future__ import annotations

import argparse
import sys

import numpy as np

from .core.config import config_dir
from .core.gain_design import Envelope, Uncertainty, design_sliding_gain
from .core.runner import Scenario, run_scenario


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--params-file', action='append', default=None,
                    help='params files to layer (default: scenarios/nominal + gains/simulation)')
    ap.add_argument('--beta-e', type=float, default=30.0, help='± %% on beta_e (default 30)')
    ap.add_argument('--cv', type=float, default=10.0, help='± %% on C_v (default 10)')
    ap.add_argument('--ps', type=float, default=20.0, help='± %% on p_S (default 20)')
    ap.add_argument('--cl', type=float, default=100.0, help='± %% on C_L (default 100)')
    ap.add_argument('--velocity-error', type=float, default=0.0, help='bound on the velocity '
                    'measurement error [m/s] (default 0)')
    ap.add_argument('--eta', type=float, default=1.0e4, help='reaching rate eta [N/s] (default 1e4)')
    ap.add_argument('--margin', type=float, default=1.2, help='factor on the measured envelope '
                    '(default 1.2)')
    ap.add_argument('--adaptive', action='store_true', help="adaptive_robust's boundary layer and "
                    'adaptation gains instead of eq (18)')
    args = ap.parse_args(argv)
    if args.adaptive:
        return _adaptive(args.params_file or [
            str(config_dir() / 'scenarios' / 'nominal.yaml'),
            str(config_dir() / 'gains' / 'simulation.yaml'),
            str(config_dir() / 'controllers' / 'adaptive_robust.yaml')], args.beta_e / 100.0)
    files = args.params_file or [str(config_dir() / 'scenarios' / 'nominal.yaml'),
                                 str(config_dir() / 'gains' / 'simulation.yaml')]
    sc = Scenario.from_files(files, 'design')
    res = run_scenario(sc)
    s = res.series
    span = sc.force.p_S - sc.force.p_R
    p_L = np.abs(s['p_b'] - s['p_t'])
    env = Envelope(stroke=sc.plant.stroke,
                   max_velocity=args.margin * float(np.max(np.abs(s['v']))),
                   max_load_pressure=min(0.99, args.margin * float(np.max(p_L)) / span),
                   max_dF_pd=args.margin * float(np.nanmax(np.abs(s['dF_pd']))),
                   velocity_error=args.velocity_error, eta=args.eta)
    unc = Uncertainty(beta_e=args.beta_e / 100.0, C_v=args.cv / 100.0, p_S=args.ps / 100.0,
                      C_L=args.cl / 100.0)
    d = design_sliding_gain(sc.force, unc, env)
    print(f'envelope (measured x {args.margin}): |v_p| <= {env.max_velocity:.4g} m/s, '
          f'|p_L| <= {env.max_load_pressure * span / 1e6:.4g} MPa, '
          f'|dF_pd/dt| <= {env.max_dF_pd:.4g} N/s, stroke {env.stroke:.4g} m')
    print(f'uncertainty: beta_e ±{args.beta_e:g} %, C_v ±{args.cv:g} %, p_S ±{args.ps:g} %, '
          f'C_L ±{args.cl:g} %, velocity error {args.velocity_error:g} m/s')
    print(d.report(sc.force.K))
    return 0


def _adaptive(files, beta_e: float) -> int:
    from .core.config import layered_params
    from .core.gain_design import adaptation_gains, boundary_layer_for_margin
    from .core.reference import Reference
    values = layered_params(files)
    phi, margin = boundary_layer_for_margin(values, 1.0 + beta_e)
    print(f'boundary layer: phi = {phi:g} N (configured {values["force_loop"]["phi"]:g} N): the '
          f'nominal model\'s inner loop does not limit-cycle up to {margin:.3g} x K (scanned '
          f'in steps of 0.02; needed >= {1.0 + beta_e:.3g}, the beta_e bound)')
    values['force_loop']['phi'] = phi
    from .core.runner import Scenario
    sc = Scenario.from_values(values, 'design')
    print(adaptation_gains(sc.position, sc.force, Reference(sc.reference), sc.run.duration,
                           sc.common.control_rate).report())
    return 0


if __name__ == '__main__':
    sys.exit(main())
