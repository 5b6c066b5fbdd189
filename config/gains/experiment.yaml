# Gain set of the paper's experiment (Fig 5): outer loop 26 Hz / damping 0.6,
# k_o = 502 1/s for the nominal cascade, K = 3e8 kg cm/s^3 = 3.0e6 N/s and Phi = 5000 N for the robust one.
position_loop:
  ros__parameters:
    k_p: 3.0e+5      # N/m
    k_v: 2000.0      # N s/m
force_loop:
  ros__parameters:
    K: 3.0e+6        # N/s
    phi: 5000.0      # N
    k_o: 502.0       # 1/s
