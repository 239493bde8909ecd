# SPA (the paper's method): the improved DWA (section 3), then the APF protection (Eqs. 6-8).
# Fields not listed keep the defaults of IDWAParams / APFParams (the paper's form and the team's
# distances: windows 2.5 m +-60 deg (widened to +-120 deg) and 0.85 m +-75 deg, d_s 0.6 m,
# 0.25 m/s). Tuned in the simulator (benchmarks/four_methods_20.py, exact sensor):
#   deflection: square   -- the clearance cone of the square 0.45 m body instead of Eq. 14's
#                           atan(r / D_R) (the paper's form passes corners too closely)
#   clearance: 0.05 m    -- added to the half-width r = 0.225 m
#   apf.beta_omni: 1.0   -- Eq. 7's repulsion gain (the APF default 4.0 pushes the robot from
#                           the closest obstacle into the next one in 0.6 m gaps)
# With these: 20/20 on seeds 0..19 (the tuning set) and 39/40 on seeds 20..59 (held out).
# The paper's form (all defaults: deflection atan, clearance 0.10, beta_omni 4.0) reaches 17/20.
idwa:
  speed: 0.25
  robot_half_width: 0.225
  clearance: 0.05
  deflection: square
  heading_rule: paper
  choice_rule: paper
  far_distance: 2.5
  far_half_sector: 1.0472
  far_wide_half_sector: 2.0944
  near_distance: 0.85
  near_half_sector: 1.309
  min_free_run: 4
  min_blocked_run: 2
  hysteresis: 0.2094
apf:
  alpha: 1.0
  beta_omni: 1.0
  safe_distance: 0.6
  speed: 0.25
  form: paper
  repulsion: closest
  boundary_gain: 1.0
accel_window: true
