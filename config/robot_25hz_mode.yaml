# Overlay for a cell whose robot has a 25 Hz lateral vibration mode (found by a
# modal test or in the spectrum of the head's position feedback). Adds the
# vibration mode to the estimator's state (docs/estimation.md); everything
# else comes from gap_tracking.yaml.
#   gap-tracking offline BAG --out RUN --config config/robot_25hz_mode.yaml

/gap_estimator:
  ros__parameters:
    filter:
      vibration_hz: 25.0
      vibration_std_mm: 0.015
      vibration_damping: 0.02
