# The baseline P-controller (flightapp/policy/baseline.py), tuned in the fast environment on the
# paper's protocol and the 1 m/s boat (see docs/EVALUATION.md, "Baseline tuning").
gains:
  kp_per_s: 2.5
  kd: 0.0
  use_height: true
