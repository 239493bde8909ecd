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
# Re-examined on 200 layouts (exact sensor) the file then reached 185/200 on seeds 0..199 (14
# contacts, 1 stuck) and 191/200 on seeds 1000..1199 (the tuning set). Every contact was corner to
# corner (the robot's corner meets a box corner at +-45/+-135 deg) while window II's chosen area
# had lo == hi: Eq. 14's edges leave no admissible heading for r = 0.275 m, idwa.area_bounds then
# "passes through the middle" of a 0.62-0.67 m gap diagonally, where the non-turning 0.45 m
# square sweeps 0.45 (|cos| + |sin|), up to 0.64 m. Hence
#   align_gain: 2.0 /s   -- ours, not the paper's: the body turns (at most 45 deg) to put a face
#                           square to its heading, so it sweeps 0.45 m, not up to 0.64 m.
# Success / 200 in exact mode on seeds 1000..1199 (tuning) and 0..199: align_gain 0 -> 191 and
# 185, 2.0 -> 199 and 199, 4.0 -> 199 and 198; 8.0 -> 194 on seeds 0..199 (turning fast sweeps
# corners; not run on the tuning set).
# Tried before it, on seeds 1000..1199, and not kept (with align_gain 0): width_margin 0.20 ->
# 151 (45 stuck: 0.6-0.65 m gaps are needed), beta_omni 2.0 -> 187, beta_omni 4 + safe_distance
# 0.45 -> 190, clearance 0.02 -> 187, deflection asin + clearance 0.10 -> 181, ahead_half_angle
# 90 deg -> 190 (crawls: 28 s), near_distance 0.70 -> 192, 0.60 -> 193 but 184 on seeds 0..199;
# code variants: refusing areas whose edges conflict -> 57 (stuck everywhere), keeping the nearer
# edge -> 178, a direction-dependent swept-width test 0.45 (|cos| + |sin|) + margin -> 149 (49
# stuck) and with no margin -> 186.
idwa:
  speed: 0.25
  robot_half_width: 0.225
  clearance: 0.05
  align_gain: 2.0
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
