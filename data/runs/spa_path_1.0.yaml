# The packaged SPA at 1 m/s on a base that accelerates at 2.5 m/s^2 (as spa_base_1.0.yaml), with the
# speed from the free run along the path instead of the ahead cone's slow zone (the IDWA's path_speed
# stage, omnilab/planning/idwa/stages.py): the base of the study spa_path_1.0_study.yaml.
# The braking counts on half of max_accel: the base trails its commands, so the velocity window
# (taken from the measured velocity) brakes at about 1.4 m/s^2, not 2.5. Values set by hand on the
# tuning seeds 1000-1099 (100 % at 1.0 and 1.25 m/s, 1.144 x the straight-run limit at 1.0 m/s).
# On validation seeds 3000-3199 (exact perception; the study's validation of its base, candidate 0):
#   1.0 m/s:  99.5 % [97.2, 99.9] success, mean time 1.131 x the straight-run limit
#   1.25 m/s: 97.5 % [94.3, 98.9] success, 1.241 x
# (spa_base_1.0.yaml there: 95.0 %, 1.16 x; the two-hour study's file, then spa_tuned_1.0.yaml: 96.5 %, 1.29 x and 96.0 % at 1.25 m/s.)
# On seeds 5000-5199: 99.5 % (199/200, a contact on 5158), 1.156 x at 1.0 m/s; 95.5 % (191/200, nine
# contacts), 1.271 x at 1.25 m/s (spa_base_1.0.yaml 95.5 % / 90.5 %, that study's file 95.0 % / 94.5 %).
# Not the aim of issue 26 either: 98 % holds at 1.0 and 95 % at 1.25 m/s, but not 1.10 x.
method: spa
speed: 1.0
perception: exact
limits: {max_accel: 2.5}
planner:
  idwa:
    braking: {brake_fraction: 0.5}
    path_speed: {rule: free_run, margin: 0.0, stop_gap: 0.2, along: both}
