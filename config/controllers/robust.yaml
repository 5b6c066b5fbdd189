# Robust cascade: sliding-mode force loop (eqs 16-17) inside the position loop (eq 20).
position_loop:
  ros__parameters:
    mode: cascade
force_loop:
  ros__parameters:
    mode: sliding
