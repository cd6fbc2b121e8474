# Phase I estimator (group `estimator`); values = the tiny preset. Schema and meaning of every key:
# src/motionfield/estimator/config.py. Pixel quantities of `augment` are native (full-camera) pixels.
data_dir: data/simgen
out_dir: models/estimator
resume_dir: models/estimator_resume
intrinsics_map: full
f_ref: 200.0
model:
  base_channels: 16
  channel_mults: [1, 2, 4, 8, 16]
  separate_up_blocks: 2
  group_size: 8
norm:
  depth_unit: 0.01
  motion_unit: 0.002
  flow_scaling: focal
  flow_px_unit: 0.25
  input_clip: 50.0
  default_depth_m: 0.5
  motion_base: rigid         # residual on a robust SE(3) fit of the lifted tracks (motionfield.estimator.motion_base;
                             # learned_rigid: the fit's track weights come from the network)
loss:
  alpha: 3.0
  huber_delta: 1.0
  base_alpha: 1.0            # learned_rigid only: + this x the motion loss of the learnt rigid base alone
optim:
  lr: 0.003
  weight_decay: 0.01
  betas: [0.9, 0.999]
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
  clean_prob: 0.25            # fraction of samples with only the clean_keep transforms (a good sensor + tracker);
                              # 0.25 cut the waving error with exact tracks from 0.130 to 0.096 mm² (README)
  clean_keep: [quantize, sensor_noise]
  # Table 3: depth white noise, sigma = LogU[0.01, 1] x 0.2 mm
  depth_white:
    enabled: true
    prob: 1.0
    sigma_m: 0.0002
    log_scale: [0.01, 1.0]
  # Table 3: depth correlated (filtered Gaussian) noise, sigma = LogU[0.01, 1] x 2 mm
  depth_correlated:
    enabled: true
    prob: 1.0
    sigma_m: 0.002
    log_scale: [0.01, 1.0]
    corr_px: [4.0, 40.0]
  # Table 3: depth boundary mask, prob 20%
  depth_boundary:
    enabled: true
    prob: 0.2
    width_px: [1.0, 4.0]
  # Table 3: depth mask iterations U{0..15}, each U[3%, 15%] of the rest; 40% set 0, 60% shifted 3-50 cm
  depth_mask_iter:
    enabled: true
    prob: 0.5
    iters: [0, 15]
    area: [0.03, 0.15]
    p_zero: 0.4
    shift_m: [0.03, 0.5]
    p_positive: 0.7
    p_persistent: 0.5
  # Table 3: pixel-flow xy white noise (1 px), drawn LogU[0.05, 1] x 1 native px
  flow_xy_white:
    enabled: true
    prob: 1.0
    sigma_px: 1.0
    log_scale: [0.05, 1.0]
  # Table 3: flow-z white noise, sigma = LogU[0.01, 1] x 0.2 mm (on frame-1 depth)
  flow_z_white:
    enabled: true
    prob: 1.0
    sigma_m: 0.0002
    log_scale: [0.01, 1.0]
  # Table 3: flow-z correlated noise, sigma = LogU[0.01, 1] x 2 mm
  flow_z_correlated:
    enabled: true
    prob: 1.0
    sigma_m: 0.002
    log_scale: [0.01, 1.0]
    corr_px: [4.0, 40.0]
  # Table 3: flow-z mask iterations U{0..15}, each U[5%, 10%], shifted by U[1, 50] mm
  flow_z_mask_iter:
    enabled: true
    prob: 0.5
    iters: [0, 15]
    area: [0.05, 0.1]
    p_zero: 0.0
    shift_m: [0.001, 0.05]
    p_positive: 0.5
    p_persistent: 0.0
  # Table 3: flow-z boundary mask, prob 20%
  flow_z_boundary:
    enabled: true
    prob: 0.2
    width_px: [1.0, 4.0]
  # sparse tracks + track-validity channel (paper sec. 3.2)
  track_dropout:
    enabled: true
    prob: 0.5
    keep_frac: [0.02, 1.0]
    min_tracks: 8
  # tracks that survive in one patch (background-filled tracking of fast objects; README "Few tracks")
  track_patch:
    enabled: false
    prob: 0.2
    keep_frac: [0.03, 0.3]
    p_half_plane: 0.5
    min_tracks: 8
  # subset masking of the object mask (paper sec. 3.2)
  subset_mask:
    enabled: true
    prob: 0.3
    keep_frac: [0.4, 0.9]
    p_half_plane: 0.5
  # realistic: stereo noise growing with z^2, both frames
  sensor_noise:
    enabled: true
    prob: 0.7
    sigma_ref_m: [0.0002, 0.002]
    z_ref_m: 0.5
  # realistic: 1 mm depth quantisation
  quantize:
    enabled: true
    prob: 0.5
    step_m: 0.001
  # realistic: edge pixels mixed with the background
  flying_pixels:
    enabled: true
    prob: 0.5
    width_px: [1.0, 3.0]
    frac: [0.05, 0.5]
    offset_m: [0.005, 0.15]
  # realistic: one-sided stereo shadow band
  shadow_holes:
    enabled: true
    prob: 0.5
    width_px: [1.0, 8.0]
  # realistic: spatially correlated tracker drift
  flow_xy_correlated:
    enabled: true
    prob: 0.5
    sigma_px: 0.5
    log_scale: [0.05, 1.0]
    corr_px: [8.0, 64.0]
  # realistic: gross track outliers with the wrong frame-1 depth
  track_outliers:
    enabled: true
    prob: 0.5
    frac: [0.002, 0.05]
    offset_px: [2.0, 30.0]
    bg_shift_m: [0.01, 0.3]
  # realistic: tracks of points hidden in frame 1 (simgen `visible` False)
  occluded_tracks:
    enabled: true
    prob: 1.0
    drop_prob: 0.3
    xy_sigma_px: 2.0
    bg_prob: 0.5
    bg_shift_m: [0.01, 0.3]
  # realistic: window trackers straddling the outline are pulled towards the static background
  flow_xy_boundary_bias:
    enabled: true
    prob: 0.5
    shrink: [0.1, 0.7]
    width_px: [8.0, 40.0]
  # realistic, after every transform: frame-1 depth is looked up at the reported (noisy) track end, so pixel-flow
  # noise carries the depth gradient into dz (an end off the object reads background); as the labelers do
  track_end_depth:
    enabled: true
    bg_shift_m: [0.01, 0.3]
