# SPA at 1 m/s (2.5 m/s^2 base) as the study data/runs/spa_window_1.0_study.yaml found it: the base
# spa_path_1.0.yaml with the velocity window around the last command (planner.window_origin:
# commanded) and seven speed-relevant parameters tuned on seeds 1000-1199:
#   omnilab tune data/runs/spa_window_1.0_study.yaml --workers 2     (budget 55 min; it ran 56 min,
#   107 candidates, none pruned; 2 workers at nice 10 on 2 cores shared with other work, load 4-16)
# On validation seeds 3000-3199, never used by the study (exact perception; the study's validation):
#   1.0 m/s:  99.0 % [96.4, 99.7] success, mean time 1.046 x the straight-run limit
#   1.25 m/s: 97.0 % [93.6, 98.6] success, 1.081 x
#   (its base, candidate 0: 99.5 % at 1.083 x, 98.5 % at 1.25 m/s; spa_path_1.0.yaml: 99.5 % at
#   1.131 x, 97.5 %)
# On seeds 5000-5199 (benchmarks/spa_time_budget.py's trials, exact): 99.5 % [97.2, 99.9] (a contact
# on 5123) at 1.056 x; 96.0 % [92.3, 98.0] at 1.25 m/s (eight contacts), 1.104 x.
# Reaches issue 26's aim on both seed sets: at least 98 % at 1.0 m/s within 1.10 x, 95 % at 1.25 m/s.
# Check it on seeds of your own:
#   omnilab sweep --config data/runs/spa_tuned_1.0.yaml --methods spa --first-seed 5000 --trials 200 --set speed=1.0,1.25
# Tuned by `omnilab tune`; the study's provenance (also best_provenance.json):
# study: spa_window_1.0
# storage: out/tune/spa_window_1.0/study.db (the study's own, not committed)
# candidate: 81
# params:
#   idwa.braking.brake_fraction: 0.7710566699177369
#   idwa.path_speed.margin: -0.016739894145763268
#   idwa.path_speed.stop_gap: 0.24868136367230617
#   idwa.speed_drops.turn_time: 0.24860636290903035
#   idwa.min_speed: 0.06810183507771442
#   idwa.face_guard.time: 0.10404759806999446
#   apf.beta_omni: 0.2698350659441211
# objectives:
#   time_ratio: 1.0397233201581026
#   success_lo: 0.9642782382838231
# tuning_seeds: 1000-1199
# validation_seeds: 3000-3199
# space:
# - idwa.braking.brake_fraction=0.55:0.95
# - idwa.path_speed.margin=-0.03:0.03
# - idwa.path_speed.stop_gap=0.05:0.3
# - idwa.speed_drops.turn_time=0.1:0.4
# - idwa.min_speed=0.05:0.25
# - idwa.face_guard.time=0.05:0.2
# - apf.beta_omni=0.25:1:log
# constraints:
# - success_rate>=0.99
# - success_rate@speed=1.25>=0.97
# sampler: tpe
# sampler_seed: 0
# startup: 8
# chunk: 50
# prune_below: 0.95
# finished_candidates: 107
# omnilab_version: 0.1.0
# written: '2026-12-24T08:25:23+00:00'
schema: 1
method: spa
speed: 1.0
perception: exact
layout:
  seed: 7
  file: null
  rules:
    n_obstacles: 8
    obstacle_size: 0.45
    obstacle_height: 0.7
    min_gap: 0.6
    start_clearance: 0.6
    wall_margin: 0.0
    random_yaw: false
    max_attempts: 200000
planner:
  idwa:
    min_speed: 0.06810183507771442
    slow_distance: 0.6
    stop_distance: 0.3
    ahead_half_angle: 0.5236
    robot_half_width: 0.225
    width_margin: 0.05
    clearance: 0.05
    far_distance: 2.5
    far_half_sector: 1.0472
    far_wide_half_sector: 2.0944
    near_distance: 0.85
    near_half_sector: 1.309
    min_free_run: 4
    min_blocked_run: 2
    chord_lines: 15
    hysteresis: 0.2094
    heading_rule: paper
    deflection: square
    choice_rule: paper
    boundary_as_obstacle: true
    goal_tolerance: 0.05
    accel_window: true
    omega: 0.0
    crossed:
      rule: middle
    braking:
      rule: braking
      brake_fraction: 0.7710566699177369
    path_speed:
      rule: free_run
      margin: -0.016739894145763268
      stop_gap: 0.24868136367230617
      along: both
    speed_drops:
      turn_time: 0.24860636290903035
      goal_slowdown: true
    widening:
      widen_after: 10
      narrow_after: 20
    face_guard:
      time: 0.10404759806999446
    alignment:
      gain: 2.0
  apf:
    alpha: 1.0
    beta: 16.0
    beta_omni: 0.2698350659441211
    safe_distance: 0.6
    form: paper
    repulsion: closest
    boundary_gain: 1.0
    arrive_radius: 0.3
    goal_tolerance: 0.05
    local_min_ratio: 0.1
    history: 40
    oscillation_flips: 3
    stall_steps: 10
    deadband: 0.0873
  accel_window: true
  repulsion_speed: decided
  window_origin: commanded
limits:
  max_omega: 2.0
  max_accel: 2.5
  max_alpha: 4.0
vision:
  obstacle_method: hsv
  obstacle_class: black
  ball_hue_lo: 10.0
  ball_hue_hi: 45.0
  ball_s_min: 120
  v_max: 70
  s_max: 255
  grey_level: 45
  grey_offset: 15.0
  red_hue_lo: 340.0
  red_hue_hi: 20.0
  red_s_min: 100
  red_v_min: 80
  blue_hue_lo: 200.0
  blue_hue_hi: 250.0
  yellow_hue_lo: 35.0
  yellow_hue_hi: 70.0
  goal_s_min: 100
  goal_v_min: 80
  min_blob_px: 500
  seed_radius_px: 0.0
  n_lines: 120
  max_range: 4.0
  sample_step_px: 0.25
  min_hit_run: 1
  filter: fast
  mask_margin_px: 2
  max_start_range: 0.8
  min_free_fraction: 0.5
  max_blind_gap_deg: 15.0
  exposure: levels
  floor_reference: 125.0
  floor_percentile: 75.0
  exposure_scale_min: 0.8
  exposure_scale_max: 1.5
  exposure_rings: 10
  exposure_sectors: 1
  black_reference: 25.0
  black_percentile: 10.0
  stop_at_boundary: false
  boundary_max_width: 0.0
  behind_mount: neighbours
  bridge_px: 12
  neighbour_lines: 2
  neighbour_tolerance: 0.1
  body_range: 0.22
  blind_memory: 0.0
  blind_memory_reach: 1.0
  edge_level: 0.0
  edge_window_px: 3
  fringe_check: false
  health:
    dark_level: 70
    max_dark_fraction: 0.9
    bright_level: 240
    bright_s_max: 40
    max_bright_fraction: 0.6
    min_contrast: 1.0
    contrast_step: 8
    frozen_frames: 5
    max_age: 0.5
    carry_verdict: true
calibration: null
camera_calibration: null
timing:
  control_rate: 20.0
  camera_fps: 15.0
  latency: 0.0
trial:
  time_limit: 60.0
  goal_tolerance: 0.15
  stall_time: 15.0
  stall_distance: 0.1
  physics_dt: 0.01
  localisation: 'true'
  destination: given
noise:
  range_noise: 0.0
  dropout: 0.0
  image_noise: 0.0
  blur_sigma: 0.0
  lighting: 0.0
  camera_preset: clean
  odometry_count_noise: 0.0
  odometry_yaw_walk: 0.0
