run:
  preset: tiny
  seed: 0
  experiment: motionfield
  device: auto
  num_threads: 0
pipeline:
  tasks:
  - rotate
  - track
  - push
  - wrench
  - insert
  labelers:
  - estimator
  - direct
  policies:
  - labeler: estimator
    head: gaussian
    variant: full
  - labeler: direct
    head: gaussian
    variant: full
  methods:
  - ours
  - direct
  imaps: []
simgen:
  out_dir: data/simgen
  height: 64
  width: 64
  num_train: 4096
  num_val: 512
  num_test: 512
  samples_per_shard: 256
  workers: 1
  shard: 0
  num_shards: 1
  compress: true
  camera:
    view: object_crop
    fov_y_deg:
    - 40.0
    - 55.0
    full_width: 640
    full_height: 480
    distance_m:
    - 0.3
    - 0.8
    crop_margin: 0.15
    crop_jitter: 0.05
  objects:
    size_m:
    - 0.04
    - 0.2
    mesh_dirs: []
    train_families:
    - box
    - cylinder
    - capsule
    - ellipsoid
    - cone
    - hull
    - composite
    - pen
    - plate
    val_families:
    - box
    - cylinder
    - capsule
    - ellipsoid
    - cone
    - hull
    - composite
    - pen
    - plate
    test_families:
    - torus
    - wrench
    - mug
    min_mask_pixels: 16
  motion:
    steps: 4
    centre_near_m: 0.03
    centre_far_prob: 0.2
    centre_far_m: 1.0
    arc_small_m:
    - 0.001
    - 0.005
    arc_large_prob: 0.5
    arc_large_max_m: 0.05
    axial_prob: 0.5
    axial_max_m:
    - 0.01
    - 0.03
    near_clip_m: 0.05
    visibility_tol_m: 0.001
sim:
  fps: 15.0
  shadows: false
  msaa_samples: 0
  round_slices: 12
  distractors: 0
  appearance_seed: 0
  layout_yaw_deg:
  - -30.0
  - 30.0
  camera:
    width: 160
    height: 120
    fovy_deg: 42.5
    look_at:
    - 0.5
    - 0.0
    - 0.02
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
    pause_s:
    - 0.0
    - 0.2
    via_offset_m: 0.015
    tremor_freq_hz: 7.0
    tremor_bandwidth_hz: 1.0
    tremor_peak_acc: 0.1
    tremor_peak_ang_acc: 1.0
    correction_prob: 0.0
    correction_offset_m:
    - 0.003
    - 0.01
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
      block_size_m:
      - 0.09
      - 0.045
      - 0.03
      pad_margin_m: 0.01
      pad_thickness_m: 0.004
      area_half_m: 0.1
      min_distance_m: 0.1
      min_yaw_change_deg: 30.0
      lift_m:
      - 0.05
      - 0.09
      pos_tol_m: 0.015
      yaw_tol_deg: 10.0
      height_tol_m: 0.01
      tilt_tol_deg: 10.0
      durations_s:
      - 0.6
      - 1.4
      - 0.7
    track:
      pen_radius_m: 0.009
      pen_length_m: 0.14
      line_length_m:
      - 0.16
      - 0.22
      line_curvature:
      - -4.0
      - 4.0
      line_radius_m: 0.004
      pitch_deg:
      - 40.0
      - 60.0
      tip_height_m:
      - 0.02
      - 0.035
      area_half_m: 0.05
      start: side
      start_half_m: 0.13
      start_clearance_m: 0.07
      start_side_m:
      - 0.08
      - 0.11
      start_along_m: 0.02
      bins: 20
      lateral_tol_m: 0.012
      min_coverage: 0.9
      max_tip_height_m: 0.08
      track_speed_mps: 0.12
      durations_s:
      - 0.5
      - 1.2
    push:
      box_size_m: 0.05
      box_mass_kg: 0.15
      box_friction: 0.5
      goal_size_m: 0.07
      paddle_m:
      - 0.012
      - 0.08
      - 0.03
      stick_m:
      - 0.018
      - 0.11
      push_distance_m:
      - 0.08
      - 0.13
      area_half_m: 0.06
      pos_tol_m: 0.02
      push_speed_mps: 0.08
      durations_s:
      - 0.5
      - 1.2
      - 0.5
    wrench:
      nut_flat_m: 0.03
      nut_height_m: 0.016
      plate_m:
      - 0.09
      - 0.01
      clearance_m: 0.002
      handle_m:
      - 0.13
      - 0.016
      - 0.007
      nut_friction_nm: 0.02
      nut_damping: 0.002
      turn_deg: 370.0
      min_turn_deg: 340.0
      area_half_m: 0.05
      start_height_m:
      - 0.05
      - 0.09
      turn_speed_dps: 170.0
      durations_s:
      - 1.2
      - 0.5
      lift: true
    insert:
      peg_m:
      - 0.02
      - 0.08
      clearance_m: 0.0025
      slot_m:
      - 0.08
      - 0.04
      insert_depth_m: 0.03
      min_depth_m: 0.02
      max_offset_m: 0.004
      max_tilt_deg: 6.0
      area_half_m: 0.1
      min_distance_m: 0.12
      min_yaw_change_deg: 15.0
      insert_speed_mps: 0.05
      durations_s:
      - 0.6
      - 1.3
      - 0.6
demos:
  task: rotate
  num_demos:
    rotate: 12
    track: 12
    push: 12
    wrench: 12
    insert: 12
  out_dir: data/demos
  max_retries: 10
  rgb_codec: mp4
  log_videos: 1
waving:
  num_videos: 32
  duration_s: 3.0
  shapes:
  - box
  - cylinder
  - capsule
  - ellipsoid
  - sphere
  - composite
  mesh_dirs: []
  mesh_prob: 0.5
  size_m:
  - 0.05
  - 0.15
  distance_m:
  - 0.28
  - 0.42
  speed_mps:
  - 0.03
  - 0.3
  rot_speed_dps:
  - 10.0
  - 120.0
  max_tilt_deg: 50.0
  out_dir: data/waving
  rgb_codec: mp4
  log_videos: 1
estimator:
  data_dir: data/simgen
  out_dir: models/estimator
  resume_dir: models/estimator_resume
  intrinsics_map: full
  f_ref: 200.0
  model:
    base_channels: 16
    channel_mults:
    - 1
    - 2
    - 4
    - 8
    - 16
    separate_up_blocks: 2
    group_size: 8
  norm:
    depth_unit: 0.01
    motion_unit: 0.002
    flow_scaling: focal
    flow_px_unit: 0.25
    input_clip: 50.0
    default_depth_m: 0.5
    motion_base: rigid
  loss:
    alpha: 3.0
    huber_delta: 1.0
    base_alpha: 1.0
  optim:
    lr: 0.003
    weight_decay: 0.01
    betas:
    - 0.9
    - 0.999
    warmup_steps: 50
    min_lr_ratio: 0.02
    grad_clip: 1.0
    ema_decay: 0.995
  train:
    epochs: 4
    batch_size: 16
    val_batch_size: 32
    val_max_samples: 0
    num_workers: 0
    checkpoint_every_steps: 100
    log_every_steps: 10
    figures: 4
    amp: true
    resume: true
  augment:
    native_focal_px: 560.0
    min_mask_pixels: 16
    max_abs_dz: 0.1
    clean_prob: 0.25
    clean_keep:
    - quantize
    - sensor_noise
    depth_white:
      enabled: true
      prob: 0.4
      sigma_m: 0.02
      log_scale:
      - 0.01
      - 1.0
    depth_correlated:
      enabled: true
      prob: 1.0
      sigma_m: 0.002
      log_scale:
      - 0.01
      - 1.0
      corr_px:
      - 4.0
      - 40.0
    depth_boundary:
      enabled: true
      prob: 0.2
      width_px:
      - 1.0
      - 4.0
    depth_mask_iter:
      enabled: true
      prob: 0.3
      iters:
      - 0
      - 6
      area:
      - 0.03
      - 0.15
      p_zero: 0.7
      shift_m:
      - 0.01
      - 0.3
      p_positive: 0.7
      p_persistent: 0.5
    flow_xy_white:
      enabled: true
      prob: 1.0
      sigma_px: 2.5
      log_scale:
      - 0.2
      - 1.0
    flow_z_white:
      enabled: true
      prob: 0.4
      sigma_m: 0.02
      log_scale:
      - 0.01
      - 1.0
    flow_z_correlated:
      enabled: true
      prob: 1.0
      sigma_m: 0.002
      log_scale:
      - 0.01
      - 1.0
      corr_px:
      - 4.0
      - 40.0
    flow_z_mask_iter:
      enabled: true
      prob: 0.3
      iters:
      - 0
      - 4
      area:
      - 0.05
      - 0.1
      p_zero: 0.0
      shift_m:
      - 0.001
      - 0.05
      p_positive: 0.5
      p_persistent: 0.0
    flow_z_boundary:
      enabled: true
      prob: 0.2
      width_px:
      - 1.0
      - 4.0
    track_dropout:
      enabled: true
      prob: 0.5
      keep_frac:
      - 0.02
      - 1.0
      min_tracks: 8
    track_patch:
      enabled: false
      prob: 0.2
      keep_frac:
      - 0.03
      - 0.3
      p_half_plane: 0.5
      min_tracks: 8
    subset_mask:
      enabled: true
      prob: 0.3
      keep_frac:
      - 0.4
      - 0.9
      p_half_plane: 0.5
    sensor_noise:
      enabled: true
      prob: 0.7
      sigma_ref_m:
      - 0.0002
      - 0.002
      z_ref_m: 0.5
    quantize:
      enabled: true
      prob: 0.5
      step_m: 0.001
    flying_pixels:
      enabled: true
      prob: 0.5
      width_px:
      - 1.0
      - 3.0
      frac:
      - 0.05
      - 0.5
      offset_m:
      - 0.005
      - 0.15
    shadow_holes:
      enabled: true
      prob: 0.5
      width_px:
      - 1.0
      - 8.0
    flow_xy_correlated:
      enabled: true
      prob: 0.5
      sigma_px: 1.0
      log_scale:
      - 0.05
      - 1.0
      corr_px:
      - 8.0
      - 64.0
    track_outliers:
      enabled: true
      prob: 0.7
      frac:
      - 0.01
      - 0.1
      offset_px:
      - 2.0
      - 30.0
      bg_shift_m:
      - 0.01
      - 0.3
    occluded_tracks:
      enabled: true
      prob: 1.0
      drop_prob: 0.3
      xy_sigma_px: 2.0
      bg_prob: 0.5
      bg_shift_m:
      - 0.01
      - 0.3
    flow_xy_boundary_bias:
      enabled: true
      prob: 0.5
      shrink:
      - 0.1
      - 0.7
      width_px:
      - 8.0
      - 40.0
    track_end_depth:
      enabled: true
      bg_shift_m:
      - 0.01
      - 0.3
label:
  task: rotate
  videos: ''
  out_dir: data/labels
  stride: 1
  frame_step: 1
  max_videos: 0
  max_frames: 0
  object: object
  target: target
  min_mask_pixels: 20
  workers: 1
  shard: 0
  num_shards: 1
  segmenter:
    name: sim
    grabcut:
      iterations: 5
      iterations_propagate: 3
      box_margin: 0.1
      crop_margin: 0.5
      sure_fg_erode: 2
      min_tracks: 8
      keep_fraction: 0.1
      tracker:
        name: lk
        background: keep
        fb_threshold_px: 1.0
        max_patch_error: 20.0
        lk:
          win_size: 15
          max_level: 2
          iterations: 30
          eps: 0.01
          min_eig_threshold: 0.0001
        dis:
          preset: medium
          finest_scale: -1
          variational_refinement_iterations: -1
        cotracker:
          checkpoint: ''
          window_len: 60
          device: auto
      sampling:
        min_points: 200
        fraction: 0.005
        erode: 1
        dense: false
    sam2:
      checkpoint: ''
      model_cfg: configs/sam2.1/sam2.1_hiera_s.yaml
      device: auto
  tracker:
    name: lk
    background: keep
    fb_threshold_px: 1.0
    max_patch_error: 20.0
    lk:
      win_size: 7
      max_level: 2
      iterations: 30
      eps: 0.01
      min_eig_threshold: 0.0001
    dis:
      preset: medium
      finest_scale: -1
      variational_refinement_iterations: -1
    cotracker:
      checkpoint: ''
      window_len: 60
      device: auto
  sampling:
    min_points: 400
    fraction: 0.005
    erode: 1
    dense: false
  labeler:
    name: direct
    direct:
      max_abs_dz: 0.1
      dense: true
      depth_lookup: nearest
      depth_edge_tol_m: 0.01
    estimator:
      checkpoint: models/estimator/best.pt
      resolution: 0
      crop_margin: 0.15
      min_crop_px: 16
      max_abs_dz: 0.1
      depth_lookup: bilinear
      depth_edge_tol_m: 0.01
      dense: true
      min_tracks: 0
      min_kept_fraction: 0.0
      rigid_fallback_min_tracks: 10
      rigid_fallback_iters: 256
      rigid_fallback_threshold_m: 0.005
      align: depth
      align_points: raw
      align_sigma_px: 0.6
      align_sigma_z_m: 0.0005
      align_iters: 10
      device: auto
      batch_size: 32
  overlay:
    videos: 1
    max_frames: 60
    arrow_step_px: 10
    arrow_gain: 4.0
    alpha: 0.6
eval_estimator:
  checkpoint: models/estimator/best.pt
  simgen_dir: data/simgen
  waving_dir: data/waving
  metrics_file: metrics/estimator.json
  plots_dir: metrics/estimator_plots
  fit:
    iters: 256
    threshold_m: 0.005
    min_points: 10
  synthetic:
    enabled: true
    split: test
    max_samples: 0
    batch_size: 64
  waving:
    enabled: true
    stride: 1
    frame_step: 1
    max_videos: 0
    max_frames: 0
    object: object
    frame: gripper
    min_mask_pixels: 20
    tracker:
      name: lk
      background: keep
      fb_threshold_px: 1.0
      max_patch_error: 20.0
      lk:
        win_size: 7
        max_level: 2
        iterations: 30
        eps: 0.01
        min_eig_threshold: 0.0001
      dis:
        preset: medium
        finest_scale: -1
        variational_refinement_iterations: -1
      cotracker:
        checkpoint: ''
        window_len: 60
        device: auto
    sampling:
      min_points: 400
      fraction: 0.005
      erode: 1
      dense: true
    decomposition: true
    fast_deg_per_s: 60.0
    trim_fraction: 0.01
    bootstrap: 2000
  robustness:
    std_mm:
    - 0.0
    - 2.0
    - 5.0
    - 10.0
    - 20.0
    max_frames: 0
  ablation:
    variants: []
    models_dir: models/estimator_ablation
    checkpoint: best.pt
    epochs: 3
  figures:
    video: 0
    max_frames: 45
    arrow_step_px: 6
    arrow_gain: 4.0
    upscale: 2
  estimator:
    checkpoint: models/estimator/best.pt
    resolution: 0
    crop_margin: 0.15
    min_crop_px: 16
    max_abs_dz: 0.1
    depth_lookup: bilinear
    depth_edge_tol_m: 0.01
    dense: true
    min_tracks: 0
    min_kept_fraction: 0.0
    rigid_fallback_min_tracks: 10
    rigid_fallback_iters: 256
    rigid_fallback_threshold_m: 0.005
    align: depth
    align_points: raw
    align_sigma_px: 0.6
    align_sigma_z_m: 0.0005
    align_iters: 10
    device: auto
    batch_size: 32
  direct:
    max_abs_dz: 0.1
    dense: true
    depth_lookup: nearest
    depth_edge_tol_m: 0.01
policy:
  task: rotate
  labeler: estimator
  head: gaussian
  variant: full
  variants:
    no_masked_noise:
    - diffusion.masked_noise=false
    no_mask_aug:
    - augment.mask=false
  task_overrides:
    track:
    - rigid.rotation_unit_deg=5.0
  labels_dir: data/labels
  out_dir: models/policy
  resume_dir: models/policy_resume
  height: 48
  width: 64
  view: crop
  crop_margin: 0.15
  crop_min_px: 16
  intrinsics_map: full
  horizon: 5
  horizon_snap_px: 2.0
  horizon_compose: chain
  output: rigid
  seed: -1
  rigid:
    rotation_unit_deg: 0.5
    vertical_unit_deg: 0.0
    twist_weight: 1.0
    residual: false
    tilt: true
    pooled_channels: []
    yaw_classes:
      bins: 0
      range_deg: 45.0
      channels:
      - 32
      - 64
      - 128
      - 128
      weight: 1.0
      readout: mode
  model:
    base_channels: 8
    channel_mults:
    - 1
    - 2
    - 4
    - 8
    - 8
    separate_up_blocks: 2
    group_size: 8
  diffusion:
    train_steps: 100
    inference_steps: 12
    beta_schedule: squaredcos_cap_v2
    prediction: sample
    timestep_spacing: trailing
    masked_noise: true
    clip_sample: false
  augment:
    mask: true
    mask_prob: 0.5
    occluders:
    - 1
    - 3
    occluder_size:
    - 0.1
    - 0.35
    max_drop_frac: 0.4
    target_mask_prob: 0.2
    edge_prob: 0.3
    brightness: 0.2
    hue_deg: 8.0
    mirror_prob: 0.0
    mirror_skip_tasks:
    - wrench
  norm:
    min_depth_scale_m: 0.005
    min_motion_scale_m: 0.0005
    min_abs_depth_scale_m: 0.05
    clip: 20.0
  loss:
    alpha: 3.0
    huber_delta: 1.0
  optim:
    lr: 0.002
    weight_decay: 0.01
    betas:
    - 0.9
    - 0.999
    batch_size: 8
    steps: 600
    epochs: 0.0
    warmup_steps: 30
    schedule: cosine
    min_lr_ratio: 0.05
    grad_clip: 1.0
    ema_decay: 0.99
  train:
    val_fraction: 0.2
    val_max_frames: 64
    val_batch_size: 32
    val_every_steps: 0
    min_valid_pixels: 8
    checkpoint_every_steps: 50
    log_every_steps: 10
    figures: 4
    resume: true
    amp: true
    turn_oversample: 1
evaluate:
  task: rotate
  method: ours
  methods:
    ours:
      label: Ours (estimator labels)
      source: checkpoint
      labeler: estimator
      head: gaussian
      variant: full
    direct:
      label: General Flow (direct labels)
      source: checkpoint
      labeler: direct
      head: gaussian
      variant: full
    oracle:
      label: Oracle labels + diffusion
      source: checkpoint
      labeler: oracle
      head: diffusion
      variant: full
    gaussian:
      label: w/o Diffusion (Gaussian head)
      source: checkpoint
      labeler: estimator
      head: gaussian
      variant: full
    no_masked_noise:
      label: w/o Diff. Masking
      source: checkpoint
      labeler: estimator
      head: diffusion
      variant: no_masked_noise
    no_mask_aug:
      label: w/o Masking Data Aug.
      source: checkpoint
      labeler: estimator
      head: diffusion
      variant: no_mask_aug
    ground_truth:
      label: Ground-truth field (loop upper bound)
      source: ground_truth
      labeler: none
      head: none
      variant: none
  out_dir: metrics/eval
  episodes: 5
  first_episode: 0
  max_steps_factor: 1.5
  min_steps: 10
  segmenter: sim
  sim_overrides: []
  policy_seed: 0
  torch_threads: 1
  control:
    gain: 2.0
    smoothing: 0.0
    reference: measured
    max_points: 1500
    min_points: 12
    ransac_iters: 64
    ransac_threshold_m: 0.003
    ransac_rel_threshold: 0.3
    min_inlier_frac: 0.2
  video:
    episodes: 1
    arrow_step_px: 8
    arrow_gain: 5.0
    alpha: 0.5
    upscale: 3
report:
  eval_dir: metrics/eval
  estimator_metrics: metrics/estimator.json
  estimator_plots: metrics/estimator_plots
  out_md: reports/summary.md
  out_json: metrics/summary.json
  tasks:
  - rotate
  - track
  - push
  - wrench
  - insert
  main_methods:
  - ours
  - direct
  - oracle
  ablation_methods:
  - gaussian
  - no_masked_noise
  - no_mask_aug
  - ours
  ablation_tasks:
  - wrench
  - insert
