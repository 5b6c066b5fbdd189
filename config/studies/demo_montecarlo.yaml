# Monte Carlo of the nominal scenario on the rig's measured sensors: 200 seeded rigs drawn with the
# plant_and_sensors spread (core/montecarlo.py: C_v x0.85..1.15, friction x0.5..2, p_S x0.75..1.05,
# spool 180..260 Hz, beta_e x0.7..1.3, moving mass x0.8..1.2; the LVDT's and the transducers' noise
# x0.5..2 of the sheet's, LVDT bias +-10 um, transducer biases +-35 kPa, the noise's seed; the truth
# only, the controllers keep their estimates and the sheet's noise model), seed 14, each rig with
# the four controllers, gains designed for the rate and the latency. make demo runs it.
#   sweep config/studies/demo_montecarlo.yaml --out out/demo_montecarlo.parquet
#   report --sweep out/demo_montecarlo.parquet --out out/demo_montecarlo
name: demo_montecarlo
description: 200 seeded rigs (plant and sensors) of the nominal scenario, four controllers
base:
  name: nominal
  scenario: [nominal]
  gains: rate_aware
controllers: [robust, nominal, adaptive_robust, pidf]
design:
  kind: monte_carlo
  n: 200
  seed: 14
  spread: plant_and_sensors
