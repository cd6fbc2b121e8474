# Group `eval_estimator` (motionfield.evaluation.estimator_config.EvalEstimatorConfig): the estimator vs the
# direct method (synthetic test split, waving set in the gripper frame, robustness to depth noise, intrinsics-map
# ablation). Every field, at the tiny preset's values. Translation MSE is in mm^2 (mean squared error norm).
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
    background: keep              # keep | mean | inpaint: fill outside the object mask before tracking
    fb_threshold_px: 1.0
    max_patch_error: 20.0
    lk:
      win_size: 7               # as label.tracker (15 px at 160x120: motion under-estimated ~20% at the outline)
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
  decomposition: true       # + both methods with exact 2D tracks / in the object frame (waving.decomposition)
  fast_deg_per_s: 60.0      # by_speed: pairs rotating faster than this are the "fast" ones
  trim_fraction: 0.01       # translation_mse_trimmed: the mean without each method's worst 1% of pairs
  bootstrap: 2000           # video resamples behind translation_mse_reduction_ci95 (0 = off)
robustness:
  std_mm:
  - 0.0
  - 2.0
  - 5.0
  - 10.0
  - 20.0
  max_frames: 0
ablation:
  variants: ${pipeline.imaps}   # the models train_estimator_ablation trains (none in the tiny preset)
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
  min_tracks: 0                 # fewer kept tracks -> RANSAC rigid fallback (0 = off)
  min_kept_fraction: 0.0        # fewer of the tracked points kept -> the same fallback (0 = off)
  rigid_fallback_min_tracks: 10  # fewer -> no motion
  rigid_fallback_iters: 256
  rigid_fallback_threshold_m: 0.005
  align: depth                  # refine the field's rigid part on frame t2's depth + the track ends (none = off)
  align_points: raw             # the depth term's points: raw depth (the network's in holes) | network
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
