# The paper's gain set of its experiment (Fig 5): outer loop 26 Hz / damping 0.6,
# k_o = 502 1/s for the nominal cascade, K = 3e8 kg cm/s^3 = 3.0e6 N/s and Phi = 5000 N for the robust one.
# Chosen by the paper for its rig at (about) 2 kHz and no latency: with another control rate or
# delay layer gains/rate_aware.yaml instead, which designs the gains for them.
position_loop:
  ros__parameters:
    gain_design: fixed   # the paper's numbers, not the rate-aware design
    k_p: 3.0e+5      # N/m
    k_v: 2000.0      # N s/m
force_loop:
  ros__parameters:
    gain_design: fixed
    K: 3.0e+6        # N/s
    phi: 5000.0      # N
    k_o: 502.0       # 1/s
