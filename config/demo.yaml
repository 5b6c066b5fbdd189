# The runs of the main job (make demo): each scenario with each controller.
# scenario: files under scenarios/ layered in order; gains: a file under gains/;
# controller_gains: a controller's own gain file for this set, layered after its controller file.
runs:
  - name: nominal
    scenario: [nominal]
    gains: simulation
    controllers: [robust, nominal, pidf, adaptive_robust]
    controller_gains: {adaptive_robust: simulation_adaptive}
  - name: cv_friction
    scenario: [nominal, cv_friction]
    gains: simulation
    controllers: [robust, nominal, pidf, adaptive_robust]
    controller_gains: {adaptive_robust: simulation_adaptive}
  - name: supply_valve
    scenario: [nominal, supply_valve]
    gains: simulation
    controllers: [robust, nominal, pidf, adaptive_robust]
    controller_gains: {adaptive_robust: simulation_adaptive}
  - name: nominal_experiment_gains
    scenario: [nominal]
    gains: experiment
    controllers: [robust, nominal]
  - name: experiment
    scenario: [nominal, experiment]
    gains: experiment
    controllers: [robust, nominal, adaptive_robust]
    controller_gains: {adaptive_robust: experiment_adaptive}
  - name: experiment_close_coupled
    scenario: [nominal, experiment_close_coupled]
    gains: experiment
    controllers: [robust, nominal, adaptive_robust]
    controller_gains: {adaptive_robust: experiment_adaptive}

# Figures of the report, in the style of the paper's: each overlays these runs (name/controller).
figures:
  - name: fig5_experiment
    title: "Robust vs nominal cascade on the paper's rig: lines, manifold accumulators (cf. Fig 5)"
    runs: [experiment/robust, experiment/nominal]
  - name: fig5_close_coupled
    title: "Robust vs nominal cascade, accumulators close-coupled to the valve"
    runs: [experiment_close_coupled/robust, experiment_close_coupled/nominal]
  - name: fig5_ideal_supply
    title: "Robust vs nominal cascade, experiment gains, ideal supply"
    runs: [nominal_experiment_gains/robust, nominal_experiment_gains/nominal]
  - name: fig6_cv_friction
    title: "Robust cascade: C_v +10 % and friction x2 vs unperturbed (cf. paper Fig 6)"
    runs: [nominal/robust, cv_friction/robust]
  - name: fig7_supply_valve
    title: "Robust cascade: supply -20 % and 200 Hz spool vs unperturbed (cf. paper Fig 7)"
    runs: [nominal/robust, supply_valve/robust]
  - name: adaptive_cv_friction
    title: "Adaptive robust cascade against the robust cascade and the PIDF: C_v +10 %, friction x2"
    runs: [cv_friction/adaptive_robust, cv_friction/robust, cv_friction/pidf]
  - name: adaptive_supply_valve
    title: "Adaptive robust cascade against the robust cascade and the PIDF: supply -20 %, 200 Hz spool"
    runs: [supply_valve/adaptive_robust, supply_valve/robust, supply_valve/pidf]
  - name: controllers_nominal
    title: "Robust cascade, nominal cascade and PIDF baseline, unperturbed rig"
    runs: [nominal/robust, nominal/nominal, nominal/pidf, nominal/adaptive_robust]
