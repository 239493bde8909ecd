# A short study on two cores: SPA at 1 m/s, 2.5 m/s^2, with the speed from the free run along the path
# (the IDWA's path_speed stage) instead of the slow zone, from spa_path_1.0.yaml (the first candidate).
# Run it with
#   omnilab tune data/runs/spa_path_1.0_study.yaml --workers 2
# (again to continue it; --trials/--timeout on the command line replace the budget here).
# Run once for 35 min (44 candidates, 3 pruned; 2 workers at nice 10, load 12-18 from other work):
# the front's best in success_lo, candidate 25, validated on seeds 3000-3199 at 95.5 % [91.7, 97.6]
# and 1.098 x at 1.0 m/s, 92.5 % [88.0, 95.4] at 1.25 m/s: faster than its base but less safe (its
# base, spa_path_1.0.yaml: 99.5 %, 1.131 x; 97.5 %). Most important for the time ratio (fANOVA):
# path_speed.margin 0.33, path_speed.stop_gap 0.17, face_guard.time 0.13.
# Paths are relative to this file.
name: spa_path_1.0
config: spa_path_1.0.yaml
out: ../../out/tune/spa_path_1.0
space:
  idwa.braking.brake_fraction: "0.3:0.8"
  idwa.path_speed.margin: "-0.05:0.03"
  idwa.path_speed.stop_gap: "0.05:0.35"
  idwa.path_speed.along: [both, heading]
  idwa.speed_drops.turn_time: "0.1:0.4"
  idwa.min_speed: "0.05:0.25"
  idwa.clearance: "0.02:0.10"
  idwa.face_guard.time: "0.05:0.3"
  idwa.alignment.gain: "0.5:4:log"
  apf.beta_omni: "0.25:2:log"
seeds: 1000-1099
validation_seeds: 3000-3199
objectives: [success_lo, time_ratio]
constraints: ["success_rate@speed=1.25>=0.95"]
chunk: 25
prune_below: 0.9
sampler: tpe
sampler_seed: 0
startup: 10
timeout: 35m
