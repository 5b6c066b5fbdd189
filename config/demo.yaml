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
