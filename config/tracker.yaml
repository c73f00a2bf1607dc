# The tracker in a live robot cell: what `gap-tracking launch --nodes
# gap_measurement,gap_estimator,offset_command` sets on top of gap_tracking.yaml
# (test_the_tracker_file_and_the_launch_file_say_what_the_launcher_does keeps them equal).
# Overlay it after the main file:
#   ros2 run gap_tracking tracker --ros-args --params-file gap_tracking.yaml \
#     --params-file tracker.yaml [--params-file my_camera.yaml] [-r __ns:=/cell1]
/**/gap_measurement:
  ros__parameters:
    max_frame_age_s: 0.01        # skip a frame older than this when taken (s; 10 frame periods)
    camera_qos: sensor_data      # BEST_EFFORT: any camera driver matches
/**/gap_estimator:
  ros__parameters:
    max_frame_age_s: 0.02        # skip a measurement older than this (s)
    use_head_position: true      # filter at the head's position at each frame's stamp
    head_wait_s: 0.005           # wait (s) for the head's feedback at a measurement's stamp
    wait_for_looks: false        # apply the vibration looks' answers when they come
    publish_filters: false       # no /gap/estimate_pf, /gap/estimate_kf beside the estimate
/**/offset_command:
  ros__parameters:
    autostart: true              # configure and activate at start (no lifecycle manager needed)
    frame_clock: auto            # node: your camera stamps on this machine's clock (PTP/NTP)
                                 # frame: a replayed bag; auto: node if at most 1 s old
    command:
      source: path               # steer by /gap/path_position
