"""The estimation stage: state-space model, particle filter, Kalman filter, BP compensator."""
