# The DWA only (Table 2): Fox, Burgard and Thrun 1997 (weights alpha 2, beta 0.2, gamma 0.2).
# Fields not listed keep the defaults of DWAParams.
dwa:
  alpha: 2.0
  beta: 0.2
  gamma: 0.2
  predict_time: 3.0
  robot_radius: 0.225
  safety_margin: 0.02
  holonomic: false
  use_boundary: true
