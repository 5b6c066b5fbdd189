# Control rate x command delay on the experiment scenario, every controller, on the rig's measured
# sensors (one period of acquisition delay besides the command delay) with the gains designed for
# each rate and latency: 4 x 3 points x 4 controllers. make demo runs the five latency_* studies
# and draws their maps (report --sweep): max |e| over rate and delay, per controller.
name: latency_experiment
description: control rate x command delay, experiment, four controllers, designed gains
base:
  name: experiment
  scenario: [nominal, experiment]
  gains: rate_aware
controllers: [robust, nominal, pidf, adaptive_robust]
design:
  kind: grid
  parameters:
    /**.control_rate: [500.0, 1000.0, 2000.0, 4000.0]   # Hz
    /**.command_delay: [0, 1, 2]                          # periods
