# Overlay for running the chain on the paper's measurement (offline
# --measurement reference): its noise is wider (integer pixels, a P1 peak that
# a spatter can take) and has outliers of half a millimetre that the default
# model's sensor-resetting jumps would follow. Chosen on the tuning seeds
# 11, 21, 31 of paper_ramp (frames 501-1000, PF alone); the test seeds are
# 3001-3005 (docs/estimation.md).
#   gap-tracking train BAG --to 500 --measurement reference \
#       --config config/paper_measurement.yaml --out W.json
#   gap-tracking offline BAG --measurement reference \
#       --config config/paper_measurement.yaml --weights W.json --out RUN

/gap_estimator:
  ros__parameters:
    filter:
      meas_std_mm: 0.04          # the paper measurement's spread (0.03 mm std, heavy tails)
      accel_std_mm_s2: 30.0
      jump_prob: 0.0             # no sensor resetting: its outliers would be followed
