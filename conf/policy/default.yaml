# Phase II motion-field policy (src/motionfield/policy/config.py; every field documented there).
# Defaults = the tiny preset. One training = (task, labeler, head, variant); DVC's matrix sets the first four.
task: rotate
labeler: estimator              # estimator (ours) | direct | oracle
head: gaussian                  # gaussian (tiny / small: trains in CPU steps) | diffusion (paper, ablations)
variant: full                   # full | a key of `variants`
variants:                       # the paper's ablations (sec. 5.2): dotted overrides of this group
  no_masked_noise:
  - diffusion.masked_noise=false
  no_mask_aug:
  - augment.mask=false
task_overrides: {}              # task -> dotted overrides for that task only, applied before the variant's
                                # (tiny: {track: [rigid.rotation_unit_deg=5.0]}; small: {track: [rigid.tilt=true,
                                # rigid.rotation_unit_deg=5.0]}: the pen pitches, the others stay upright)
labels_dir: data/labels         # reads <labels_dir>/<task>/<labeler>/
out_dir: models/policy          # writes <out_dir>/<task>/<labeler>/<head>[-<variant>]/{policy.pt,metrics.json}
resume_dir: models/policy_resume
height: 48                      # policy input resolution (multiples of 16 with 5 U-Net levels)
width: 64
view: crop                      # full (whole image, the paper) | crop (box around object + target; K carries it)
                                # tiny: crop (the whole frame at 48x64 leaves ~12x5 px of a 9 cm block)
crop_margin: 0.15
crop_min_px: 16
intrinsics_map: full            # full | coords | inv_focal | none
horizon: 5                      # predict the motion horizon x label.stride frames ahead (labels composed)
horizon_snap_px: 2.0            # a chained track landing between labeled pixels takes the nearest within this
                                # (0 = exact pixels only: the sparse direct labels lost most of their fast frames)
horizon_compose: chain          # chain (follow each pixel through the labels) | rigid (the product of the
                                # labels' own Kabsch fits: keeps the estimator's turn, README Horizon) | lever
                                # (the chain, each hop corrected by the label's rotation of the point's lever arm)
output: rigid                   # field (every pixel's motion, the paper) | rigid (pooled SE(3) twist votes
                                # evaluated at the predicted points; our addition, see policy/config.py)
seed: -1                        # training seed (init, batches, augmentation, val split); -1 = run.seed
rigid:
  rotation_unit_deg: 0.5        # rotation of one normalised twist unit (about the horizontal axes: tilt)
  vertical_unit_deg: 0.0        # ... about the world's vertical (yaw, from the videos' T_bc); 0 = rotation_unit_deg
  twist_weight: 1.0             # + this x masked Huber of the twist against the twist fitted to the label
  residual: false               # add the per-pixel motion head (non-rigid parts)
  tilt: true                    # false: translation + yaw only (4 DoF); needs T_bc
  pooled_channels: []           # e.g. [32, 64, 128, 128]: a pooled CNN's twist added to the votes' mean; [] = off
  yaw_classes:                  # the yaw as classification over bins (HL-Gauss targets) from a pooled CNN
    bins: 0                     # 0 = off (the votes regress the yaw)
    range_deg: 45.0             # bins centred on [-range, range] deg per prediction
    channels: [32, 64, 128, 128]
    weight: 1.0                 # x the cross-entropy
    readout: mode               # mode (the likeliest bin) | mean (expected yaw) at prediction time
model:                          # estimator.unet.UNet (appendix A: 48 base channels, 5 levels, dual head)
  base_channels: 8
  channel_mults: [1, 2, 4, 8, 8]
  separate_up_blocks: 2
  group_size: 8
diffusion:                      # appendix A: DDIM, 100 train steps, squaredcos_cap_v2, 12 steps, no clipping
  train_steps: 100
  inference_steps: 12
  beta_schedule: squaredcos_cap_v2
  prediction: sample            # sample (x0, the paper's regression loss) | epsilon
  timestep_spacing: trailing
  masked_noise: true
  clip_sample: false
augment:                        # random object masking + brightness / hue; no random shift
  mask: true
  mask_prob: 0.5
  occluders: [1, 3]
  occluder_size: [0.1, 0.35]
  max_drop_frac: 0.4
  target_mask_prob: 0.2
  edge_prob: 0.3
  brightness: 0.2
  hue_deg: 8.0
  mirror_prob: 0.0              # mirror about the camera's vertical plane (flip + x negated; roll-free camera)
  mirror_skip_tasks: [wrench]   # tasks with a handedness (a right-hand thread) are never mirrored
norm:
  min_depth_scale_m: 0.005
  min_motion_scale_m: 0.0005
  min_abs_depth_scale_m: 0.05
  clip: 20.0
loss:
  alpha: 3.0
  huber_delta: 1.0
optim:                          # paper: lr 1e-4, wd 0.01, batch 48, 1000 epochs (see experiment/paper.yaml)
  lr: 0.002
  weight_decay: 0.01
  betas: [0.9, 0.999]
  batch_size: 8                 # tiny: 600 x 8 beats 300 x 16 in the same ~50 s (val EPE 25.7 vs 33.9 mm)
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
  turn_oversample: 1            # frames whose label turns > 3 deg about the vertical, this many times per epoch
