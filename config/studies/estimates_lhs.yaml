# How wrong may the force loop's model be? A Latin hypercube over the controller's estimates of the
# bulk modulus and the valve coefficient (factors of the nominal, the plant keeps the rig's truth)
# and the boundary layer Phi (absolute), nominal scenario, 64 points, robust and adaptive cascades.
name: estimates_lhs
description: force-loop estimates beta_e, C_v and Phi by Latin hypercube, nominal scenario
base:
  name: nominal
  scenario: [nominal]
  gains: rate_aware
controllers: [robust, adaptive_robust]
design:
  kind: latin_hypercube
  n: 64
  seed: 3
  parameters:
    force_loop.beta_e: {scale: [0.7, 1.3]}     # x the estimate 1.0e9 Pa
    force_loop.C_v: {scale: [0.85, 1.15]}      # x the estimate 3.41e-6 m^3/(s A sqrt(Pa))
    force_loop.phi: {range: [2000.0, 5000.0]}  # N (robust: 3000, adaptive: 3500; K = k_o*phi)
