# Stage record_demos (src/motionfield/sim/config.py: DemosConfig). One DVC stage per task: the matrix sets
# demos.task. Videos: <out_dir>/<task>/<task>_<index>/ + manifest.json.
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
