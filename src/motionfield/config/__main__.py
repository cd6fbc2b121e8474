"""``python -m motionfield.config dump-params [overrides...]`` regenerates params.yaml from conf/;
``python -m motionfield.config show [overrides...]`` prints the validated composition."""
from __future__ import annotations

import sys

from omegaconf import OmegaConf

from motionfield.config import PARAMS_FILE, ConfigError, compose, dump_params, validate


def main(argv: list[str]) -> int:
    if not argv or argv[0] not in {"dump-params", "show"}:
        print(__doc__, file=sys.stderr)
        return 2
    cmd, overrides = argv[0], argv[1:]
    try:
        cfg = compose(overrides)
        validate(cfg)
    except ConfigError as err:
        print(f"config error: {err}", file=sys.stderr)
        return 1
    if cmd == "show":
        print(OmegaConf.to_yaml(cfg))
    else:
        print(f"wrote {dump_params(PARAMS_FILE, overrides)}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
