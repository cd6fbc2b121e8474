"""Stage ``simgen``: Phase I synthetic 3D motion field data -> ``data/simgen`` (see motionfield.simgen.pipeline)."""
from motionfield.stage import stage_main
from motionfield.simgen.pipeline import run

if __name__ == "__main__":
    stage_main("simgen", run)
