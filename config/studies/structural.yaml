# The controllers on rigs that differ from their model in structure: the structural spread
# (core/montecarlo.py), 207 rigs of seed 37: first each deviation alone at a realistic size
# (friction: a Stribeck exponent of 1, v_s x3, F_c and F_s x2; spool overlap 3 %; flow gain +-10 %
# by direction; a slower valve: 150 Hz spool, damping 0.8, a 400 Hz amplifier lag; a specimen of
# 2e5 N/m and 1000 N s/m; a payload of the moving mass again; the oil: beta_e x0.6, 0.5 % air,
# C_L x10, external leakage 5e-14 m^3/(s Pa)), then 200 rigs drawing all of them together with
# C_v x0.6..1.4, friction x0.3..3, beta_e x0.6..1.3, m_p x0.7..1.5 (wider than the adaptive
# laws' projection bounds). The truth only: the controllers keep their nominal model.
# Ranges are ESTIMATES (the rig sheet's "How real rigs differ").
#   sweep config/studies/structural.yaml --out out/structural.parquet
#   report --sweep out/structural.parquet --out out/structural
name: structural
description: 207 rigs outside the controllers' model (each deviation alone, then all together)
base:
  name: nominal
  scenario: [nominal]
  gains: rate_aware
controllers: [robust, nominal, adaptive_robust, pidf]
design:
  kind: monte_carlo
  n: 207
  seed: 37
  spread: structural
