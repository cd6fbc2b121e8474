"""Stage ``record_waving``: the robot gripper waves random objects -> ``data/waving`` (motionfield.sim.record)."""
from motionfield.sim.record import run_waving
from motionfield.stage import stage_main

if __name__ == "__main__":
    stage_main("record_waving", run_waving)
