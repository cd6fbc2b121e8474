# The pipeline. Each stage is a thin Hydra app in stages/ over the library in src/motionfield/;
# under DVC it reads the committed params.yaml (`--config-dir . --config-name params`).
# `dvc exp run -S key=value` recomposes params.yaml from conf/ (Hydra composition, see .dvc/config).
stages: {}
