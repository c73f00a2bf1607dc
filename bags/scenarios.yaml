# The regression suite of our own scenarios: every scenario, two seeds each.
#   gap-tracking regress bags/scenarios.yaml          (make regress; make test runs it too)
#
# Seeds 6001 and 6002 were never used to tune, train or choose anything
# (tuning: the scenarios' default seeds 11-51; BP training: paper_ramp seed 11,
# frames 1-500; renderer calibration: 12-15; more tuning and checking seeds:
# 24-25, 34-35, 44-45, 52-55, 62-65, 72-75, 84-85, 2001-2003, 3001-3007,
# 4001-4006, docs/estimation.md; the paper-noise test: 5001-5005). Each case is
# rendered by the suite itself, so the suite needs no bag files.
#
# Bounds are our accuracy targets: the PF + BP estimate at most half the raw
# measurement's RMSE and never more than 1.02 x the PF's (the compensator never
# hurts), the PF no worse than the measurement, and on the paper's ramp (frames
# 501-1000) the paper's Table 3 PF + BP row. Two scenarios are scored as the
# paper's protocol and their nature ask:
#   - vibration: the estimator finds the 25 Hz robot mode by itself within the
#     first ~90 ms and models it from then on; the first frames are unmodelled.
#     Scored from frame 501 (the paper's protocol: frames 1-500 are the learning
#     ones) at <= 0.5 x, over the whole run at <= 0.55 x. With the mode in the
#     config (config/robot_25hz_mode.yaml) from the first frame: the default 0.5 x.
#   - tacks: the frames with a tack on the P1 row show no gap (5 % of them, the
#     measurement invalid) and the estimate coasts through them: scored over the
#     frames where the measurement and the estimate both have a value
#     (scored: both), the PF beside the measurement on the same frames.
#   - narrowing: for 0.4 s there is no gap (a quarter of the frames invalid).
# (The ridge-width limits were chosen on tacks, mismatch and narrowing's default
# seeds 61, 71, 81.)
defaults:
  mode: offline
  expect:
    pf_bp.rmse_mm: [{max: 0.5, of: measured.rmse_mm}, {max: 1.02, of: pf.rmse_mm}]
    pf.rmse_mm: {max: 1.0, of: measured.rmse_mm}
    measured.valid_fraction: {min: 0.95}
    pf_bp.valid_fraction: {min: 0.95}
    command.max_abs_offset_mm: {max: 0.5}
cases:
  - {scenario: paper_ramp, seed: 6001}
  - {scenario: paper_ramp, seed: 6002}
  - scenario: paper_ramp
    seed: 6001
    name: paper_ramp-6001-table3
    from: 501
    to: 1000
    expect: &table3
      pf_bp.min_mm: {min: -0.0444}
      pf_bp.max_mm: {max: 0.0298}
      pf_bp.mean_abs_mm: {max: 0.0133}
      pf_bp.variance_mm2: {max: 2.729e-4}
  - {scenario: paper_ramp, seed: 6002, name: paper_ramp-6002-table3, from: 501, to: 1000,
     expect: *table3}
  - {scenario: sine, seed: 6001}
  - {scenario: sine, seed: 6002}
  - {scenario: step, seed: 6001}
  - {scenario: step, seed: 6002}
  # Through the node graph, frame k+1 after estimate k: equals the offline case, drops nothing.
  - scenario: step
    seed: 6001
    name: step-6001-lockstep
    mode: lockstep
    expect: {frames.dropped: {max: 0}}
  - scenario: vibration
    seed: 6001
    expect: &unmodelled          # the mode found, not configured: the whole run
      pf_bp.rmse_mm: [{max: 0.55, of: measured.rmse_mm}, {max: 1.02, of: pf.rmse_mm}]
      pf.rmse_mm: {max: 0.6, of: measured.rmse_mm}
  - {scenario: vibration, seed: 6002, expect: *unmodelled}
  - {scenario: vibration, seed: 6001, name: vibration-6001-after-500, from: 501}
  - {scenario: vibration, seed: 6002, name: vibration-6002-after-500, from: 501}
  - {scenario: vibration, seed: 6001, name: vibration-6001-25hz-mode,
     config: ../config/robot_25hz_mode.yaml}
  - {scenario: vibration, seed: 6002, name: vibration-6002-25hz-mode,
     config: ../config/robot_25hz_mode.yaml}
  - {scenario: dropout, seed: 6001}
  - {scenario: dropout, seed: 6002}
  - scenario: tacks
    seed: 6001
    scored: both                 # the tacks hide the gap: scored where both have a value
    expect: &tacks
      measured.valid_fraction: {min: 0.93}
  - {scenario: tacks, seed: 6002, scored: both, expect: *tacks}
  # The brighter plate's step is taken out of the ridge's centre: to the target.
  - {scenario: mismatch, seed: 6001}
  - {scenario: mismatch, seed: 6002}
  - scenario: narrowing
    seed: 6001
    expect: &closed              # a third of the run has no gap to measure
      measured.valid_fraction: {min: 0.6}
      pf_bp.valid_fraction: {min: 0.6}
  - {scenario: narrowing, seed: 6002, expect: *closed}
