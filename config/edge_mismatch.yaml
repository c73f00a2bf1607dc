# Overlay for joints whose plates differ in brightness across the gap (edge
# mismatch: one plate higher, hotter or more reflective), seen in the images as
# a step in the gray level under the ridge on the P1 row. The step pulls the
# ridge's measured centre towards the brighter plate (our `mismatch` scenario:
# +0.003 mm); the measurement estimates the step over the last 300 frames and
# takes its pull out (docs/estimation.md). Off by default: on a ramp across the
# beam, or a gap that closes, the estimate wanders and costs accuracy there.
# Everything else comes from gap_tracking.yaml.
#   gap-tracking offline BAG --out RUN --config config/edge_mismatch.yaml

/gap_measurement:
  ros__parameters:
    measurement:
      edge_step_frames: 300
