#!/usr/bin/env python3
"""Rebuild every shipped network (sumo_net/NAME.net.xml) from its plain-XML sources, or with --check exit 1 when a
committed network differs from a rebuild. --site NAME limits either to one network."""

import argparse
import sys

from occ_cosim.world import network


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--check", action="store_true", help="compare the committed networks with a rebuild")
    parser.add_argument("--site", choices=network.built_networks(), help="only this network")
    args = parser.parse_args()
    names = [args.site] if args.site else network.built_networks()
    status = 0
    for name in names:
        path = network.net_file(name)
        if not args.check:
            network.build(name)
            print(f"wrote {path}")
        elif network.committed_matches_rebuild(name):
            print(f"{path.name}: matches a rebuild of its sources")
        else:
            print(f"{path.name}: differs from a rebuild; run scripts/build_net.py", file=sys.stderr)
            status = 1
    return status


if __name__ == "__main__":
    sys.exit(main())
