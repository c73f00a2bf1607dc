# Overlay for a cell whose robot has a 25 Hz lateral vibration mode (found by a
# modal test, in the spectrum of the head's position feedback, or by the
# estimator itself: it logs "vibration mode found"). Adds the mode to the
# estimator's state from the first frame (docs/estimation.md); without it the
# estimator finds the mode after about 0.3 s. Everything else comes from
# gap_tracking.yaml.
#   gap-tracking offline BAG --out RUN --config config/robot_25hz_mode.yaml

/**/gap_estimator:
  ros__parameters:
    filter:
      vibration_hz: 25.0
      vibration_std_mm: 0.015
      vibration_damping: 0.02
