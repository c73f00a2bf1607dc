# gap_tracking — the one config: geometry, calibration and every core's parameters.
# ROS 2 parameter layout: pass it to any node with `--ros-args --params-file`. The node keys
# (/**/gap_estimator) match the node in any namespace (`-r __ns:=/cell1`).
# The ROS-free cores (renderer, measurement, filters, evaluation) read this same file.
# Units are in the names: _px pixels, _mm millimetres on the workpiece, _hz, _dn gray levels.

/**:
  ros__parameters:
    camera:                      # shared by every node: renderer, measurement, evaluation
      width_px: 320              # columns as delivered (here: y, across the seam)
      height_px: 256             # rows as delivered (here: x, along the weld)
      frame_rate_hz: 1000.0
      mm_per_px: 0.0088          # C_cal = 0.88 mm / 100 px (11.4 px per 0.1 mm)
      beam_row_px: 200           # keyhole centre row in the delivered image (camera fixed to the head)
      beam_col_px: 160           # keyhole centre column in the delivered image (L_center)
      advance: down              # where the weld advances in the delivered image: down (larger rows), up, right, left
      mirror: false              # image mirrored across the weld's axis (down/up: columns flipped)
      p1_ahead_px: 45            # P1 profile 45 px ahead of the keyhole: the paper's row 245
      channel: gray              # rgb8/bgr8: gray, red, green, blue or max carries the NIR
      frame_id: ir_camera_optical_frame
      hardware_id: ir_camera     # the camera's device name in /diagnostics
      bit_depth: 0               # bits a mono16 camera fills (10, 12: low bits); 0 = the encoding's (8 / 16)
    frames:                      # REP 103 (x forward, y left, z up); docs/architecture.md
      seam: gap_seam             # deviation, width, estimate, truth: x along the weld, y across the seam
      base: base_link            # head and path position: y along the robot's lateral correction axis

/**/weld_sim:
  ros__parameters:
    renderer:                    # the synthetic NIR camera (docs/renderer.md)
      pool_peak: 0.70
      pool_front_mm: 0.32
      pool_back_mm: 0.90
      pool_half_width_mm: 0.45
      ridge_peak: 0.50
      gap_width_mm: 0.10
      ridge_decay_mm: 0.90
      ridge_heat_range_mm: 0.45
      keyhole_radius_mm: 0.10
      keyhole_fluct: 0.12
      ridge_wander_mm: 0.012
      tip_length_mm: 0.14
      tip_lean: 0.85
      tip_wander_mm: 0.055
      process_corr_frames: 1.0
      spatter_rate: 0.2
      spatter_peak: 1.6
      plume_peak: 0.10
      plume_sigma_mm: 0.45
      plume_flicker: 0.5
      read_noise_dn: 2.0
      shot_dn_per_dn: 0.25
      prnu: 0.02
      dsnu_dn: 1.5
      dark_dn: 6.0
      camera_seed: 7
      exposure_gain: 1.0         # gain x exposure time, relative (an auto-exposure step: 0.8, 1.2)

/**/gap_measurement:
  ros__parameters:
    reference:                   # the paper's measurement, kept as the reference method
      keyhole_threshold_dn: 250
    measurement:                 # the production measurement (docs/estimation.md)
      ridge_width_mm: 0.10       # the gap width: the heated ridge's expected width
      band_half_rows: 2
      search_mm: 0.29            # the P1 peak is looked for within +-0.29 mm of where the ridge was last found
      track_window: true         # the search window follows the ridge (false: stays on the beam)
      track_lost_frames: 30      # 30 frames without a ridge: the window goes back to the beam
      min_ridge_snr: 8.0
      min_ridge_contrast: 0.08
      keyhole_level: 0.98
      keyhole_min_px: 30
      keyhole_patch_mm: 0.45
      tip_rows: 2
      p1_std_mm: 0.012
      p2_std_mm: 0.06
      gate_mm: 0.20
      ambiguity_ratio: 0.6
      allow_p1_only: true
      allow_p2_only: false
      min_ridge_width_ratio: 0.3 # a P1 peak narrower than 0.3 x ridge_width_mm: a spatter streak
      max_ridge_width_ratio: 2.0 # wider than 2 x: a tack weld or a bead on the P1 row, a closed gap
      edge_step_frames: 300      # the plates' brightness step (edge mismatch) averaged over 300 frames; 0 = off

/**/gap_estimator:
  ros__parameters:
    filter:                      # particle filter on Eq. 13-15 (docs/estimation.md)
      algorithm: rao_blackwell   # each particle a Kalman filter (docs/estimation.md); bootstrap = the paper's
      n_particles: 100           # rao_blackwell: 100 track as 1000 do; bootstrap: config/bootstrap_pf.yaml
      resampling: residual       # the paper's; also systematic, stratified, multinomial
      ess_threshold: 1.0         # 1.0 = resample every frame, as the paper
      accel_std_mm_s2: 60.0
      meas_std_mm: 0.015         # scale of the production measurement's noise (its std ~0.012 mm)
      meas_dof: 9.0              # Student-t likelihood; 0 = Gaussian
      pos_std_mm: 0.0            # robot path jitter per frame (random walk); 0 = off
      jump_prob: 0.0             # steps: the confirm below re-centres the filter on them
      jump_mm: 0.15
      init_range_mm: 0.5
      init_rate_mm_s: 1.0
      max_dt_s: 0.05
      vibration_hz: 0.0          # robot vibration mode; 0 = the paper's 3-state model
      vibration_std_mm: 0.015
      vibration_damping: 0.005
      find_vibration: true       # none configured: look for one in the measurements (diagnostics: vibration_hz)
      vibration_min_hz: 8.0      # and at least where a mode makes 2 cycles a look (2 kHz, 256 frames: 15.6 Hz)
      vibration_max_hz: 200.0
      vibration_snr: 50.0        # peak power / the band's median power
      vibration_min_amplitude_ratio: 0.25  # a mode below 0.25x the measurement noise std is not modelled
      vibration_window_frames: 256  # the looks that keep a mode found
      vibration_first_window_frames: 80  # quick looks (least-squares sinusoids, every 8 frames) find one sooner
      vibration_delay_frames: 8  # a mode found / refined / lost at frame k is applied at k + 8 (the node looks in a worker process)
      recover_sigma: 10.0
      recover_frames: 5
      max_abs_measurement_mm: 5.0  # beyond it a measurement is none (NaN)
      coast_s: 0.03              # valid this long without a valid measurement (dropout bursts: 20 ms)
      coast_curve_frames: 100    # coasting, the seam curves on as the rate changed over these frames (0: straight)
      accel_follow_ratio: 0.0    # 3: acceleration noise >= 3x the seam's RMS acceleration, for strongly curved seams open loop (docs/estimation.md); 0: fixed
      reacquire_frames: 3        # then start over from 3 consecutive measurements that agree ...
      reacquire_spread_mm: 0.08  # ... within 0.08 mm: a stray first value is not followed
      confirm_sigma: 5.0         # a measurement 5 spreads off the prediction is held a frame ...
      confirm_spread_mm: 0.04    # ... and taken when the next is within 0.04 mm of it (a step), else dropped
      seed: 1
      run_kf: true
    compensator:
      enabled: true
      weights: bp_compensator.json
      fallback_to_pf: true
      gate: true                 # fade the correction out while the innovations are unlike training
      gate_on_ratio: 1.3         # full correction up to 1.3x the training frames' slow innovation RMS
      gate_off_ratio: 1.6        # none from 1.6x (a curved seam, an unmodelled vibration)
      gate_tau_frames: 300.0
      gate_spike_ratio: 4.0      # a transient (a step, a re-acquisition) stops it at once

/**/offset_command:
  ros__parameters:
    autostart: false             # a lifecycle node: the launcher sets true (README: offset_command)
    command:                     # gains and limits are live: ros2 param set works mid-run
      kp_per_s: 60.0
      ki_per_s2: 600.0
      offset_gain: 0.9
      lead_dead_time_s: 0.004    # the robot interface's dead time: the goal leads by it
      max_lead_s: 0.05           # longest prediction (frame age + dead time)
      rate_window_frames: 20     # seam rate fitted over this many frames
      max_seam_rate_mm_s: 5.0    # ... and limited to this (a step is met, not extrapolated)
      rate_fit_max_rms_mm: 0.01  # no rate when the window scatters more than this (a step)
      source: path               # path (/gap/path_position) or deviation (/gap/estimate + head)
      deadband_mm: 0.005
      max_velocity_mm_s: 20.0
      max_accel_mm_s2: 5000.0    # 0.5 g: a 0.15 mm step is met within 18 ms (2000: 21 ms)
      max_offset_mm: 2.0
      watchdog_s: 0.05           # stop after this long without a valid estimate; never steer by an older frame
      twist_position_gain_per_s: 20.0  # cmd_twist: + this x (setpoint - newest head position)
      deadline_s: 0.0            # QoS deadline offered on the command topics (0: none)
      publish_twist: true
      publish_offset: true
      command_frame_id: tool0
      hardware_id: welding_head  # the axis the commands drive, in /diagnostics

/**/servo_sim:
  ros__parameters:
    servo:                       # simulated lateral axis (README: servo_sim)
      dead_time_s: 0.004
      time_constant_s: 0.005
      max_velocity_mm_s: 50.0
      travel_mm: 5.0
      substep_s: 0.0005
      publish_rate_hz: 1000.0
      command_timeout_s: 0.02     # stop when commands stop, as RSI / EGM do
      input: offset               # obey cmd_offset (setpoint) or cmd_twist (velocity)
      clock: stamps               # stamps (frame time) or system (wall clock; the launcher sets it)
