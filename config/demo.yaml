# The runs of the main job (make demo): each scenario with each controller.
# scenario: files under scenarios/ layered in order; gains: a file under gains/.
runs:
  - name: nominal
    scenario: [nominal]
    gains: simulation
    controllers: [robust, nominal, pidf]
  - name: cv_friction
    scenario: [nominal, cv_friction]
    gains: simulation
    controllers: [robust, nominal, pidf]
  - name: supply_valve
    scenario: [nominal, supply_valve]
    gains: simulation
    controllers: [robust, nominal, pidf]
  - name: nominal_experiment_gains
    scenario: [nominal]
    gains: experiment
    controllers: [robust, nominal]

# Figures of the report, in the style of the paper's: each overlays these runs (name/controller).
figures:
  - name: fig5_experiment_gains
    title: "Robust vs nominal cascade, experiment gains (cf. paper Fig 5; ideal supply here)"
    runs: [nominal_experiment_gains/robust, nominal_experiment_gains/nominal]
  - name: fig6_cv_friction
    title: "Robust cascade: C_v +10 % and friction x2 vs unperturbed (cf. paper Fig 6)"
    runs: [nominal/robust, cv_friction/robust]
  - name: fig7_supply_valve
    title: "Robust cascade: supply -20 % and 200 Hz spool vs unperturbed (cf. paper Fig 7)"
    runs: [nominal/robust, supply_valve/robust]
  - name: controllers_nominal
    title: "Robust cascade, nominal cascade and PIDF baseline, unperturbed rig"
    runs: [nominal/robust, nominal/nominal, nominal/pidf]
