# Scenario "identification": an excitation run to identify the rig's model from (`identify`).
# A band multisine: components on 1 Hz multiples log-spaced over 1-150 Hz, equal displacement
# below 5 Hz and equal acceleration above (the fast ones reach the spool and the oil column, the
# slow ones the friction over the speeds), Schroeder phases (a low crest factor), the peak of x_d
# 8 mm (within the 102 mm stroke with room for the following-error limit), 10 s after a 0.5 s
# ramp-in. The band's top and the peak are ESTIMATES for the default rig: on another rig keep the
# top below the oil column's frequency and the peak inside the stroke. Layer after
# scenarios/nominal.yaml with a controller file (controllers/pidf.yaml: it needs no model; see
# the manual) and gains/rate_aware.yaml; add scenarios/identification_friction.yaml for the
# Stribeck hump (a second run, given to identify with this one).
plant:
  ros__parameters:
    duration: 10.5              # s
reference:
  ros__parameters:
    kind: multisine
    multisine_form: band
    multisine_band: [1.0, 150.0]        # Hz
    multisine_count: 24
    multisine_period: 1.0               # s
    multisine_spectrum: acceleration
    multisine_corner_frequency: 5.0     # Hz
    amplitude: 0.008                    # m, the peak of x_d
    ramp_time: 0.5                      # s
recorder:
  ros__parameters:
    metrics_start: 0.5          # s
