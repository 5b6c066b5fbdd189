# Monte Carlo of the nominal scenario (issue 15): 200 seeded plants drawn with issue 14's spread
# (core/montecarlo.py SPREAD: C_v x0.85..1.15, friction x0.5..2, p_S x0.75..1.05, spool 180..260 Hz,
# beta_e x0.7..1.3, moving mass x0.8..1.2; the plant's truth only, the controllers keep their
# estimates), seed 14 as test_adaptive's Monte Carlo, each plant with the four controllers. make demo
# runs it.
#   sweep config/studies/demo_montecarlo.yaml --out out/demo_montecarlo.parquet
#   report --sweep out/demo_montecarlo.parquet --out out/demo_montecarlo
name: demo_montecarlo
description: 200 seeded plants of the nominal scenario (issue 14's spread), four controllers
base:
  name: nominal
  scenario: [nominal]
  gains: simulation
  controller_gains: {adaptive_robust: simulation_adaptive}
controllers: [robust, nominal, adaptive_robust, pidf]
design:
  kind: monte_carlo
  n: 200
  seed: 14
  spread: issue14
