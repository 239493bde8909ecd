# The original DWA (Fox 1997) with the same APF protection as SPA (Table 2's "DWA + APF").
# Fields not listed keep the defaults of DWAParams / APFParams. The APF is SPA's (same
# beta_omni), so the two methods differ only in the planner that proposes the velocity.
dwa:
  alpha: 2.0
  beta: 0.2
  gamma: 0.2
  predict_time: 3.0
  robot_radius: 0.225
  safety_margin: 0.02
  holonomic: false
  use_boundary: true
apf:
  alpha: 1.0
  beta_omni: 1.0
  safe_distance: 0.6
  form: paper
  repulsion: closest
  boundary_gain: 1.0
accel_window: true
