"""Stage ``record_demos``: human-hand demonstrations of one task -> ``data/demos/<task>`` (motionfield.sim.record)."""
from motionfield.sim.record import run_demos
from motionfield.stage import stage_main

if __name__ == "__main__":
    stage_main("record_demos", run_demos)
