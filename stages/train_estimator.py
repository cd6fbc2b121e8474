"""Stage ``train_estimator``: data/simgen -> models/estimator (see motionfield.estimator.pipeline).

Multi-GPU / multi-process: ``torchrun --nproc_per_node=N -m stages.train_estimator [overrides]`` (DDP; rank 0
writes and logs).
"""
from motionfield.estimator.pipeline import run
from motionfield.stage import stage_main

if __name__ == "__main__":
    stage_main("train_estimator", run)
