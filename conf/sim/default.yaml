# The simulated world (src/motionfield/sim/config.py documents every field; each task's config sits next to
# the task in src/motionfield/sim/tasks/<task>.py). Defaults = the tiny preset. Metres, degrees, seconds.
fps: 15.0
shadows: false
msaa_samples: 0
round_slices: 12
distractors: 0
appearance_seed: 0
layout_yaw_deg: [-30.0, 30.0]     # absolute yaws of the task layouts (starts, pads, headings): what 12 demos cover;
                                  # the yaw changes a task asks for keep their ranges; paper preset: [-180, 180]
camera:
  width: 160
  height: 120
  fovy_deg: 42.5
  look_at: [0.5, 0.0, 0.02]
  distance_m: 0.45
  elevation_deg: 55.0
  azimuth_deg: 0.0
sensor:
  enabled: true
  strength: 1.0
  stereo_shadows: true
  baseline_m: 0.05
  native_width: 640
  stereo_focal_px: 383.0
  disparity_noise_px: 0.05
  disparity_corr_noise_px: 0.08
  noise_corr_px: 12.0
  depth_unit_m: 0.001
  min_depth_m: 0.1
  max_depth_m: 3.0
  edge_threshold_m: 0.01
  flying_prob: 0.04
  edge_dropout_prob: 0.25
  dropout_base: 0.07
  dropout_motion: 0.5
  dropout_blob_px: 5.0
  blur_scale_px: 8.0
  exposure_s: 0.01
hand:
  speed: 1.25
  speed_jitter: 0.25
  segment_jitter: 0.15
  time_warp: 0.3
  pause_s: [0.0, 0.2]
  via_offset_m: 0.015
  tremor_freq_hz: 7.0
  tremor_bandwidth_hz: 1.0
  tremor_peak_acc: 0.1
  tremor_peak_ang_acc: 1.0
  correction_prob: 0.0              # an aimed move's end (insert's entry) missed and corrected (demos only)
  correction_offset_m: [0.003, 0.01]
  correction_yaw_deg: 6.0
  correction_s: 0.4
robot:
  max_speed_mps: 1.0
  max_angular_speed_dps: 600.0
physics:
  timestep: 0.002
  weld_timeconst: 0.01
  contact_timeconst: 0.004
  holder_mass: 0.6
  noslip_iterations: 0
tasks:
  rotate:
    block_size_m: [0.09, 0.045, 0.03]
    pad_margin_m: 0.01
    pad_thickness_m: 0.004
    area_half_m: 0.1
    min_distance_m: 0.1
    min_yaw_change_deg: 30.0
    lift_m: [0.05, 0.09]
    pos_tol_m: 0.015
    yaw_tol_deg: 10.0
    height_tol_m: 0.01
    tilt_tol_deg: 10.0
    durations_s: [0.6, 1.4, 0.7]
  track:
    pen_radius_m: 0.009
    pen_length_m: 0.14
    line_length_m: [0.16, 0.22]
    line_curvature: [-4.0, 4.0]
    line_radius_m: 0.004
    pitch_deg: [40.0, 60.0]
    tip_height_m: [0.02, 0.035]
    area_half_m: 0.05
    start: side                 # side (beside the cable's first point: the approach never crosses the cable) | anywhere
    start_half_m: 0.13
    start_clearance_m: 0.07
    start_side_m: [0.08, 0.11]
    start_along_m: 0.02
    bins: 20
    lateral_tol_m: 0.012
    min_coverage: 0.9
    max_tip_height_m: 0.08
    track_speed_mps: 0.12
    durations_s: [0.5, 1.2]
  push:
    box_size_m: 0.05
    box_mass_kg: 0.15
    box_friction: 0.5
    goal_size_m: 0.07
    paddle_m: [0.012, 0.08, 0.03]
    stick_m: [0.018, 0.11]
    push_distance_m: [0.08, 0.13]
    area_half_m: 0.06
    pos_tol_m: 0.02
    push_speed_mps: 0.08
    durations_s: [0.5, 1.2, 0.5]
  wrench:
    nut_flat_m: 0.03
    nut_height_m: 0.016
    plate_m: [0.09, 0.01]
    clearance_m: 0.002
    handle_m: [0.13, 0.016, 0.007]
    nut_friction_nm: 0.02
    nut_damping: 0.002
    turn_deg: 370.0
    min_turn_deg: 340.0
    area_half_m: 0.05
    start_height_m: [0.05, 0.09]
    turn_speed_dps: 170.0
    durations_s: [1.2, 0.5]
    lift: true                # the demo lifts the wrench off after the turn (false: it ends engaged)
  insert:
    peg_m: [0.02, 0.08]
    clearance_m: 0.0025
    slot_m: [0.08, 0.04]
    insert_depth_m: 0.03
    min_depth_m: 0.02
    max_offset_m: 0.004
    max_tilt_deg: 6.0
    area_half_m: 0.1
    min_distance_m: 0.12
    min_yaw_change_deg: 15.0
    insert_speed_mps: 0.05
    durations_s: [0.6, 1.3, 0.6]
