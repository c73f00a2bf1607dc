# Overlay for running the chain on the paper's measurement (offline
# --measurement reference): its noise is wider (integer pixels, a P1 peak that
# a spatter can take) and has outliers of half a millimetre that the default
# model's sensor-resetting jumps would follow. Its slow noise changes along
# the ramp (the slow innovation RMS 1.0x the training frames' on frames 1-500,
# 1.6x from frame 650 on seed 4002), so the innovation gate would judge the
# noise, not the model: the correction is always applied, as the paper does.
# Chosen on the tuning seeds 11, 21, 31 and 4001-4006 of paper_ramp (frames
# 501-1000); the test seeds are 5001-5005 (docs/estimation.md).
#   gap-tracking train BAG --to 500 --measurement reference \
#       --config config/paper_measurement.yaml --out W.json
#   gap-tracking offline BAG --measurement reference \
#       --config config/paper_measurement.yaml --weights W.json --out RUN

/**/gap_estimator:
  ros__parameters:
    filter:
      meas_std_mm: 0.04          # the paper measurement's spread (0.03 mm std, heavy tails)
      accel_std_mm_s2: 30.0
      jump_prob: 0.0             # no sensor resetting: its outliers would be followed
    compensator:
      gate: false                # the correction always applied
