# The robust cascade's two main gains on the Fig 6 scenario (C_v +10 %, friction x2): the sliding
# gain K of the force loop against the position gain k_p of the outer loop (k_v held at 7000 N s/m,
# so the damping ratio of eq (21) falls from 1.43 to 0.82 along k_p), full factorial, 4 x 5 = 20 runs.
name: gain_grid
description: force_loop.K x position_loop.k_p on cv_friction, robust cascade
base:
  name: cv_friction
  scenario: [nominal, cv_friction]
  gains: rate_aware         # K and k_p given here are kept: the rest is designed
controllers: [robust]
design:
  kind: grid
  parameters:
    force_loop.K: [1.5e+6, 3.0e+6, 4.5e+6, 6.0e+6]            # N/s (paper: 3.0e6)
    position_loop.k_p: {start: 5.0e+5, stop: 1.5e+6, num: 5}  # N/m (paper: 1.1e6)
