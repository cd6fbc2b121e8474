# Phase I synthetic 3D motion field data (src/motionfield/simgen/config.py documents every field).
# Defaults = the tiny preset. Lengths in metres, angles in degrees.
out_dir: data/simgen
height: 64                    # output resolution of every sample (non-square allowed)
width: 64
num_train: 4096
num_val: 512
num_test: 512
samples_per_shard: 256
workers: 1                    # local processes (0 = one per core); output bytes do not depend on it
shard: 0                      # hydra multirun: job simgen.shard of simgen.num_shards writes every N-th shard
num_shards: 1
compress: true
camera:
  view: object_crop           # object_crop | full
  fov_y_deg: [40.0, 55.0]
  full_width: 640             # full frame the object crop is taken from
  full_height: 480
  distance_m: [0.3, 0.8]
  crop_margin: 0.15
  crop_jitter: 0.05
objects:
  size_m: [0.04, 0.20]        # largest dimension
  mesh_dirs: []               # e.g. [data/meshes/ycb] -> family mesh:ycb
  train_families: [box, cylinder, capsule, ellipsoid, cone, hull, composite, pen, plate]
  val_families: [box, cylinder, capsule, ellipsoid, cone, hull, composite, pen, plate]
  test_families: [torus, wrench, mug]   # unseen shapes
  min_mask_pixels: 16
motion:
  steps: 4                    # samples per object: fractions 1/4 .. 4/4 of one screw motion
  centre_near_m: 0.03
  centre_far_prob: 0.2
  centre_far_m: 1.0
  arc_small_m: [0.001, 0.005]
  arc_large_prob: 0.5
  arc_large_max_m: 0.05
  axial_prob: 0.5
  axial_max_m: [0.01, 0.03]
  near_clip_m: 0.05
  visibility_tol_m: 0.001
