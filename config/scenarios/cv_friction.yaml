# Scenario "cv_friction" (paper Fig 6): the controller underestimates the valve coefficient by 10 %
# (true C_v is 1.1 x the estimate) and the true friction is twice the controller's estimate.
# Everything else as scenarios/nominal.yaml; layer this file after it.
plant:
  ros__parameters:
    C_v: 3.7546753849536463e-06   # m^3/(s A sqrt(Pa)), 1.1 x 3.4133e-6
    F_c: 300.0                    # N, 2 x 150
    F_s: 400.0                    # N, 2 x 200
    sigma_v: 2000.0               # N s/m, 2 x 1000
