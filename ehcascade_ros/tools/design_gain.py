"""Gain design for a scenario: what each loop designs at start-up, and the sliding gain's bound.

    design_gain [--params-file F ...] [--bounds-from IDENTIFIED.json]
                [--beta-e 30] [--cv 10] [--ps 20] [--cl 100] [--velocity-error V] [--eta 1e4]
                [--margin 1.2]

First the rate-aware design (core.gain_design: (G1)-(G3) and the PIDF's rule) at the files'
control rate, command delay, measurement delay and sensor chain, the values each loop takes at
start-up and the gains given by hand it keeps. Then eq (18): the smallest sliding gain K for ± %
bounds on the rig's parameters around the controller's estimates, over the operating envelope
(stroke, peak |v_p|, |p_L|, |Ḟ_pd|) measured by running the scenario once in-process with the
configured controller, inflated by ``--margin``; the velocity error the bound allows for is the
loop's own estimate's (observer, differentiator) measured in that run, times the margin, unless
``--velocity-error`` is given. It prints each term of eq (18) and whether the K the force loop
runs with satisfies it, and the verdict the force loop logs at start-up (core.robust_check): K_min,
the boundary layer K = K_min needs at k_o and whether the actuator's pressure force allows it.
"""

from __future__ import annotations

import argparse
import sys

import numpy as np

from ..core.config import config_dir, layered_params
from ..core.gain_design import DESIGNED, Envelope, cascade_design
from ..core.robust_check import BOX, check_eq18, uncertainty_box
from ..core.runner import Scenario, run_scenario


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--params-file', action='append', default=None,
                    help='params files to layer (default: scenarios/nominal + gains/rate_aware)')
    ap.add_argument('--beta-e', type=float, default=None, help='± %% on beta_e (default 30)')
    ap.add_argument('--cv', type=float, default=None, help='± %% on C_v (default 10)')
    ap.add_argument('--ps', type=float, default=None, help='± %% on p_S (default 20)')
    ap.add_argument('--cl', type=float, default=None, help='± %% on C_L (default 100)')
    ap.add_argument('--bounds-from', metavar='IDENTIFIED.json', default=None,
                    help='identify\'s --json: the ± %% on beta_e, C_v, C_L (and p_S where a '
                         'supply transducer was recorded) from its 95 %% intervals, for what it '
                         'identified; an option given explicitly wins')
    ap.add_argument('--velocity-error', type=float, default=None, help='bound on the velocity '
                    'estimate\'s error [m/s] (default: measured in the run, times --margin)')
    ap.add_argument('--eta', type=float, default=1.0e4, help='reaching rate eta [N/s] (default 1e4)')
    ap.add_argument('--margin', type=float, default=1.2, help='factor on the measured envelope '
                    '(default 1.2)')
    args = ap.parse_args(argv)
    given = {name: getattr(args, option) / 100.0 for name, option, _ in BOX
             if getattr(args, option) is not None}
    try:
        unc, sources = uncertainty_box(args.bounds_from, given)
    except (OSError, ValueError, KeyError) as exc:
        print(f'design_gain: --bounds-from {args.bounds_from}: {exc}', file=sys.stderr)
        return 1
    files = args.params_file or [str(config_dir() / 'scenarios' / 'nominal.yaml'),
                                 str(config_dir() / 'gains' / 'rate_aware.yaml')]
    try:
        values = layered_params(files)
        sc = Scenario.from_values(values, 'design', files=files)
    except ValueError as exc:
        print(f'design_gain: {exc}', file=sys.stderr)
        return 1
    c = sc.common
    latency = c.command_delay + sc.position_sensors.measurement_delay
    cd = cascade_design(c.control_rate, latency, sc.position.m_p)
    print(f'rate-aware design at {c.control_rate:g} Hz, latency {latency} '
          f'period{"" if latency == 1 else "s"} '
          f'(measurement delay {sc.position_sensors.measurement_delay} + command delay '
          f'{c.command_delay}): k_o {cd.k_o:.4g} 1/s, position loop {cd.omega_n / (2 * np.pi):.3g} Hz '
          f'(zeta 1), adaptation rate {cd.adaptation_rate:.3g} 1/s, valve-gain adaptation '
          f'{"on" if cd.valve_gain_adaptation else "off (latency above 2.5 ms)"}')
    for node in DESIGNED:
        report = sc.design.get(node)
        if report is None:
            print(f'  {node}: gain_design fixed, the gains as given')
        else:
            for line in report.lines():
                print(f'  {node}: {line}')
    res = run_scenario(sc)
    s = res.series
    span = sc.force.p_S - sc.force.p_R
    p_L = np.abs(s['p_b'] - s['p_t'])
    dv = s['v_est'] - s['v']
    measured_dv = float(np.nanmax(np.abs(dv[len(dv) // 6:])))     # after the start-up transient
    v_err = args.margin * measured_dv if args.velocity_error is None else args.velocity_error
    env = Envelope(stroke=sc.plant.stroke,
                   max_velocity=args.margin * float(np.max(np.abs(s['v']))),
                   max_load_pressure=min(0.99, args.margin * float(np.max(p_L)) / span),
                   max_dF_pd=args.margin * float(np.nanmax(np.abs(s['dF_pd']))),
                   velocity_error=v_err, eta=args.eta)
    check = check_eq18(sc.force, unc, env, sources)
    print(f'envelope (measured x {args.margin}): |v_p| <= {env.max_velocity:.4g} m/s, '
          f'|p_L| <= {env.max_load_pressure * span / 1e6:.4g} MPa, '
          f'|dF_pd/dt| <= {env.max_dF_pd:.4g} N/s, stroke {env.stroke:.4g} m')
    print(f'uncertainty: {check.box_text()}, velocity estimate error {v_err:.3g} m/s'
          + (f' (measured {measured_dv:.3g} m/s, {sc.position_velocity.velocity_source})'
             if args.velocity_error is None else ''))
    print(check.design.report())
    if sc.force.mode == 'sliding':
        print(check.verdict())
    else:
        print(f'(force loop mode {sc.force.mode}: eq (18) is the sliding law\'s; for it: '
              f'{check.verdict()})')
    return 0


if __name__ == '__main__':
    sys.exit(main())
