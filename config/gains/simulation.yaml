# The paper's gain set of its simulations (Figs 6, 7): outer loop 50 Hz / damping 1.0,
# K = 3e8 kg cm/s^3 = 3.0e6 N/s, Phi = 3000 N; within the boundary layer K/Phi = 1000 1/s = k_o.
# Chosen by the paper for its rig at (about) 2 kHz and no latency: with another control rate or
# delay layer gains/rate_aware.yaml instead, which designs the gains for them.
position_loop:
  ros__parameters:
    gain_design: fixed   # the paper's numbers, not the rate-aware design
    k_p: 1.1e+6      # N/m
    k_v: 7000.0      # N s/m
force_loop:
  ros__parameters:
    gain_design: fixed
    K: 3.0e+6        # N/s
    phi: 3000.0      # N
    k_o: 1000.0      # 1/s
