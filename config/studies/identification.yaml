# The identification checked over perturbed plants: 20 seeded plants drawn with the identification
# spread (core/montecarlo.py: C_v x0.85..1.15, friction F_c, F_s, sigma_v together x0.5..2
# log-uniform, beta_e x0.7..1.3, spool 180..260 Hz, each its own sensor noise draw; the truth
# only, the controllers keep their estimates), each run on the measured sensors with the PIDF in
# the loop on the band multisine, identified as `identify` does: each row holds every
# estimate, its error against the plant's truth and whether the truth lies in its 95 % interval.
#   sweep config/studies/identification.yaml --out out/identification.parquet
#   report --sweep out/identification.parquet --out out/identification
name: identification
description: 20 perturbed plants identified from the band multisine, PIDF in the loop
base:
  name: identification
  scenario: [nominal, identification]
  gains: rate_aware
controllers: [pidf]
analysis: identification
design:
  kind: monte_carlo
  n: 20
  seed: 11
  spread: identification
