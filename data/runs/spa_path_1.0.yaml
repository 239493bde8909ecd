# The packaged SPA at 1 m/s on a base that accelerates at 2.5 m/s^2 (as spa_base_1.0.yaml), with the
# speed from the free run along the path instead of the ahead cone's slow zone (the IDWA's path_speed
# stage, omnilab/planning/idwa/stages.py): the base of the study spa_path_1.0_study.yaml.
# The braking counts on half of max_accel: the base trails its commands, so the velocity window
# (taken from the measured velocity) brakes at about 1.4 m/s^2, not 2.5.
method: spa
speed: 1.0
perception: exact
limits: {max_accel: 2.5}
planner:
  idwa:
    braking: {brake_fraction: 0.5}
    path_speed: {rule: free_run, margin: 0.0, stop_gap: 0.2, along: both}
