# Group `label` (motionfield.label.config.LabelConfig): RGBD videos -> labeled motion fields.
# Every field, at the tiny preset's values. Output: <out_dir>/<task>/<labeler.name>/; input: `videos`
# (empty = data/demos/<task>). Backends: segmenter sim|grabcut|sam2, tracker lk|dis|cotracker,
# labeler direct|oracle|estimator (estimator needs labeler.estimator.checkpoint).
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
      background: keep              # keep only: the mask of the frame it warps to is not known yet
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
  background: keep              # keep | mean | inpaint: fill outside the object mask before tracking
  fb_threshold_px: 1.0
  max_patch_error: 20.0
  lk:
    win_size: 7                 # px at 160x120: a 15-px window straddles the outline and under-estimates the motion ~20% (paper preset: 21 at 640x480)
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
    depth_lookup: nearest       # the authors' parser (General Flow); bilinear = edge-aware, as the estimator
    depth_edge_tol_m: 0.01
  estimator:
    checkpoint: models/estimator/best.pt
    resolution: 0
    crop_margin: 0.15
    min_crop_px: 16
    max_abs_dz: 0.1
    depth_lookup: bilinear      # dz read edge-aware bilinear at the track's sub-pixel end (nearest: as direct)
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
overlay:
  videos: 1
  max_frames: 60
  arrow_step_px: 10
  arrow_gain: 4.0
  alpha: 0.6
