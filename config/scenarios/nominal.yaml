# Scenario "nominal": the plant is exactly the controller's model (shared/rig-parameters.md).
# Reference (paper gives none; an ESTIMATE): x_d = 10 mm sin(2 pi 5 Hz t) with a 0.2 s raised-cosine
# ramp-in, 1.2 s long, metrics over the last five cycles (t >= 0.2 s).
# Layer with a controller file and a gain file, e.g.
#   --params-file scenarios/nominal.yaml --params-file gains/simulation.yaml --params-file controllers/robust.yaml
/**:
  ros__parameters:
    control_rate: 2000.0        # Hz (ESTIMATE: the paper does not state its rate)
plant:
  ros__parameters:
    duration: 1.2               # s
reference:
  ros__parameters:
    kind: sine
    amplitude: 0.010            # m
    frequency: 5.0              # Hz
    ramp_time: 0.2              # s
recorder:
  ros__parameters:
    metrics_start: 0.2          # s
