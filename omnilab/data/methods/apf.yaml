# The APF only (Table 2): Khatib's field as the paper writes it (Eqs. 5.1-5.3).
# Fields not listed keep the defaults of APFParams.
apf:
  alpha: 1.0
  beta: 16.0
  safe_distance: 0.6
  repulsion: closest
  boundary_gain: 1.0
