# A study on two cores: SPA at 1 m/s, 2.5 m/s^2, from spa_path_1.0.yaml with the velocity window
# around the last command (planner.window_origin: commanded, omnilab/planning/spa.py) instead of
# the measured velocity: the base then brakes and accelerates at its max_accel, not at about half
# of it, so the braking rules may count on more of it (brake_fraction). Candidate 0 is its base
# (brake_fraction 0.7, set by hand on seeds 1000-1099: 100 %, 1.100 x; 100 % at 1.25 m/s).
# The first objective is the time ratio: the best is the fastest candidate of the front that holds
# the constraints (99 % at 1.0 m/s and 97 % at 1.25 m/s on the tuning seeds).
# Run it with
#   omnilab tune data/runs/spa_window_1.0_study.yaml --workers 2
# (again to continue it; --trials/--timeout on the command line replace the budget here).
# Paths are relative to this file.
name: spa_window_1.0
config: spa_path_1.0.yaml
set: ["planner.window_origin=commanded", "planner.idwa.braking.brake_fraction=0.7"]
out: ../../out/tune/spa_window_1.0
space:
  idwa.braking.brake_fraction: "0.55:0.95"
  idwa.path_speed.margin: "-0.03:0.03"
  idwa.path_speed.stop_gap: "0.05:0.3"
  idwa.speed_drops.turn_time: "0.1:0.4"
  idwa.min_speed: "0.05:0.25"
  idwa.face_guard.time: "0.05:0.2"
  apf.beta_omni: "0.25:1:log"
seeds: 1000-1199
validation_seeds: 3000-3199
objectives: [time_ratio, success_lo]
constraints: ["success_rate>=0.99", "success_rate@speed=1.25>=0.97"]
chunk: 50
prune_below: 0.95
sampler: tpe
sampler_seed: 0
startup: 8
timeout: 55m
