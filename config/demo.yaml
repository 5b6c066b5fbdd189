# The runs of the main job (make demo): each scenario with each controller.
# scenario: files under scenarios/ layered in order; gains: a file under gains/;
# controller_gains: a controller's own gain file for this set, layered after its controller file.
# Every run is on the rig's measured sensors (no velocity sensor: the observer) with gains designed
# for its rate and latency (gains/rate_aware.yaml), except the runs named *_ideal, the paper's
# simulation conditions (ideal sensors, its simulation gains) for Figs 6 and 7, and the
# *_paper_gains runs, the paper's experiment gains on the measured sensors for Fig 5.
runs:
  - name: nominal
    scenario: [nominal]
    gains: rate_aware
    controllers: [robust, nominal, pidf, adaptive_robust]
  - name: cv_friction
    scenario: [nominal, cv_friction]
    gains: rate_aware
    controllers: [robust, nominal, pidf, adaptive_robust]
  - name: supply_valve
    scenario: [nominal, supply_valve]
    gains: rate_aware
    controllers: [robust, nominal, pidf, adaptive_robust]
  - name: experiment
    scenario: [nominal, experiment]
    gains: rate_aware
    controllers: [robust, nominal, pidf, adaptive_robust]
  - name: experiment_close_coupled
    scenario: [nominal, experiment_close_coupled]
    gains: rate_aware
    controllers: [robust, nominal, pidf, adaptive_robust]
  # the paper's Fig 5: its experiment gains (fixed), the measured sensors
  - name: experiment_paper_gains
    scenario: [nominal, experiment]
    gains: experiment
    controllers: [robust, nominal]
  - name: nominal_paper_gains
    scenario: [nominal]
    gains: experiment
    controllers: [robust, nominal]
  # the paper's Figs 6, 7 under its simulation conditions: ideal sensors, its simulation gains
  - name: nominal_ideal
    scenario: [nominal, ideal_sensors]
    gains: simulation
    controllers: [robust, nominal]
  - name: cv_friction_ideal
    scenario: [nominal, cv_friction, ideal_sensors]
    gains: simulation
    controllers: [robust]
  - name: supply_valve_ideal
    scenario: [nominal, supply_valve, ideal_sensors]
    gains: simulation
    controllers: [robust]

# Figures of the report, in the style of the paper's: each overlays these runs (name/controller).
figures:
  - name: fig5_experiment
    title: "Robust vs nominal cascade, the paper's experiment gains: lines, manifold accumulators (cf. Fig 5)"
    runs: [experiment_paper_gains/robust, experiment_paper_gains/nominal]
  - name: fig5_ideal_supply
    title: "Robust vs nominal cascade, the paper's experiment gains, ideal supply"
    runs: [nominal_paper_gains/robust, nominal_paper_gains/nominal]
  - name: fig6_cv_friction
    title: "Robust cascade, ideal sensors, paper gains: C_v +10 % and friction x2 vs unperturbed (cf. Fig 6)"
    runs: [nominal_ideal/robust, cv_friction_ideal/robust]
  - name: fig7_supply_valve
    title: "Robust cascade, ideal sensors, paper gains: supply -20 % and 200 Hz spool vs unperturbed (cf. Fig 7)"
    runs: [nominal_ideal/robust, supply_valve_ideal/robust]
  - name: fig6_cv_friction_measured
    title: "Robust cascade on the rig's sensors, designed gains: C_v +10 % and friction x2 vs unperturbed"
    runs: [nominal/robust, cv_friction/robust]
  - name: adaptive_cv_friction
    title: "Adaptive robust cascade against the robust cascade and the PIDF: C_v +10 %, friction x2"
    runs: [cv_friction/adaptive_robust, cv_friction/robust, cv_friction/pidf]
  - name: adaptive_supply_valve
    title: "Adaptive robust cascade against the robust cascade and the PIDF: supply -20 %, 200 Hz spool"
    runs: [supply_valve/adaptive_robust, supply_valve/robust, supply_valve/pidf]
  - name: controllers_nominal
    title: "Robust cascade, nominal cascade, PIDF baseline and adaptive robust cascade, unperturbed rig"
    runs: [nominal/robust, nominal/nominal, nominal/pidf, nominal/adaptive_robust]
  - name: controllers_experiment
    title: "The four controllers on the paper's rig with its lines and manifold accumulators"
    runs: [experiment/robust, experiment/nominal, experiment/pidf, experiment/adaptive_robust]
