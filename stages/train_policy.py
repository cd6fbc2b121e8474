"""Stage ``train_policy``: labeled videos of one (task, labeler) -> a trained policy (library:
``motionfield.policy.pipeline``). ``python -m stages.train_policy policy.task=push policy.head=gaussian``;
multi-GPU: ``torchrun --nproc_per_node=N -m stages.train_policy ...``."""
from motionfield.policy.pipeline import run
from motionfield.stage import stage_main

if __name__ == "__main__":
    stage_main("train_policy", run)
