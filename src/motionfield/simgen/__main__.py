"""``python -m motionfield.simgen merge --out data/simgen PART_DIR...``: join the per-job outputs of a sharded
run (hydra multirun over ``simgen.shard``) into one dataset; ``... info DIR``: print a dataset's manifest summary."""
from __future__ import annotations

import argparse
import sys

from motionfield.simgen.shards import SimgenDataError, SimgenNotFoundError, merge_parts, read_manifest


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m motionfield.simgen", description=__doc__)
    sub = ap.add_subparsers(dest="cmd", required=True)
    m = sub.add_parser("merge", help="join the part folders of a sharded run")
    m.add_argument("--out", required=True, help="dataset folder to write (replaced atomically)")
    m.add_argument("parts", nargs="+", help="job output folders, each holding manifest.part-*.json")
    i = sub.add_parser("info", help="summarise a dataset")
    i.add_argument("root")
    args = ap.parse_args(argv)
    try:
        if args.cmd == "merge":
            man = merge_parts(args.parts, args.out)
            print(f"wrote {args.out}: counts {man['counts']}, config_hash {man['config_hash']}")
        else:
            man = read_manifest(args.root)
            print(f"{args.root}: {man['height']}x{man['width']} {man['view']}, counts {man['counts']}, "
                  f"seed {man['seed']}, config_hash {man['config_hash']}")
    except (SimgenDataError, SimgenNotFoundError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
