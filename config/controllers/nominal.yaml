# Nominal cascade: near input-output linearizing force loop (eq 11) inside the position loop (eq 20).
position_loop:
  ros__parameters:
    mode: cascade
force_loop:
  ros__parameters:
    mode: nominal
