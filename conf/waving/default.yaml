# Stage record_waving (src/motionfield/sim/config.py: WavingConfig): the robot gripper waves random objects in
# front of the camera (paper sec. 5.1). mesh_dirs: folders of unseen shapes, e.g. [data/meshes/ycb].
num_videos: 32
duration_s: 3.0
shapes: [box, cylinder, capsule, ellipsoid, sphere, composite]
mesh_dirs: []
mesh_prob: 0.5
size_m: [0.05, 0.15]
distance_m: [0.28, 0.42]
speed_mps: [0.03, 0.3]
rot_speed_dps: [10.0, 120.0]
max_tilt_deg: 50.0
out_dir: data/waving
rgb_codec: mp4
log_videos: 1
