# @package _global_
# Preset "tiny": the default; the whole DAG in 25-45 minutes on a 2-core CPU (README, Quick start).
run:
  preset: tiny
simgen:                   # = conf/simgen/default.yaml (~40 s on one core, ~140 MB)
  height: 64
  width: 64
  num_train: 4096
  num_val: 512
  num_test: 512
estimator:                # = conf/estimator/default.yaml (~2M parameters, a few minutes on CPU)
  model:
    base_channels: 16
  optim:
    lr: 0.003
  train:
    epochs: 4
    batch_size: 16
  augment:                # + noise matched to the sim sensor + LK/DIS tracker (eval_estimator finding: Table-3
    depth_mask_iter:      # flow-z mask iterations leave dz uncorrelated with dZ (corr 0.18) and the model
      prob: 0.3           # never learns dZ); white depth / dz noise up to 2 cm for the robustness curve
      iters: [0, 6]
      p_zero: 0.7
      shift_m: [0.01, 0.3]
    flow_z_mask_iter:
      prob: 0.3
      iters: [0, 4]
    flow_xy_white:        # sim tracker: median ~1.2, p90 ~5 native px
      sigma_px: 2.5
      log_scale: [0.2, 1.0]
    flow_xy_correlated:
      sigma_px: 1.0
    track_outliers:
      prob: 0.7
      frac: [0.01, 0.1]
    depth_white:
      prob: 0.4
      sigma_m: 0.02
    flow_z_white:
      prob: 0.4
      sigma_m: 0.02
label:                    # = conf/label/default.yaml: every frame pair, sim masks, LK tracks
  stride: 1
eval_estimator:           # = conf/eval_estimator/default.yaml: the whole test split and waving set
  ablation:
    epochs: 3
evaluate:                 # = conf/evaluate/default.yaml: 5 held-out episodes per task x method
  episodes: 5
  max_steps_factor: 1.5
sim:                      # = conf/sim/default.yaml: 160x120 at 15 fps; demos ~3-4 s
  fps: 15.0
  camera:
    width: 160
    height: 120
  hand:
    speed: 1.25
demos:                    # = conf/demos/default.yaml: 12 human demos per task
  num_demos: {rotate: 12, track: 12, push: 12, wrench: 12, insert: 12}
waving:                   # = conf/waving/default.yaml: 32 videos of 3 s (1440 frame pairs)
  num_videos: 32
  duration_s: 3.0
policy:                   # = conf/policy/default.yaml: 48x64 crop view, 8-base 5-level U-Net, 600 steps of 8,
  view: crop
  horizon: 5              # motion 5 frames (1/3 s) ahead
  optim:
    batch_size: 8
    steps: 600
  task_overrides:         # the pen's 40-60-deg pitch in 5-deg units, or it outweighs the carry to the cable in the
    track: [rigid.rotation_unit_deg=5.0]   # twist loss (session 19, small preset; the README's "Output")
