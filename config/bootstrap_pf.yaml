# The paper's bootstrap particle filter (sampled states, 1000 particles) instead of the
# default Rao-Blackwellised one, with the model it needs: a sampled rate is only spread by the
# acceleration noise and thinned by resampling, so it is run on a wider model than the data's
# (acceleration 100 mm/s^2, noise scale 0.02 mm) and re-draws a few particles around the
# measurement each frame (jump_prob, "sensor resetting"). Overlay:
#   gap-tracking offline BAG --out RUN --config config/bootstrap_pf.yaml
/**/gap_estimator:
  ros__parameters:
    filter:
      algorithm: bootstrap
      n_particles: 1000
      accel_std_mm_s2: 100.0
      meas_std_mm: 0.02
      jump_prob: 0.002
