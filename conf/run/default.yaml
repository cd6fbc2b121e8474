preset: tiny
seed: 0
experiment: motionfield
device: auto
num_threads: 0                 # torch / OpenCV threads per process (0 = library default: all cores; smoke: 1)
