preset: tiny
seed: 0
experiment: motionfield
device: auto
num_threads: 0
