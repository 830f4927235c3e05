#!/usr/bin/env python3
"""Rebuild sumo_net/fremont.net.xml from its plain-XML sources, or with --check exit 1 when the committed network
differs from a rebuild."""

import argparse
import sys

from occ_cosim import network


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--check", action="store_true", help="compare the committed network with a rebuild")
    args = parser.parse_args()
    if args.check:
        if network.committed_matches_rebuild():
            print(f"{network.NET_FILE.name}: matches a rebuild of its sources")
            return 0
        print(f"{network.NET_FILE.name}: differs from a rebuild; run scripts/build_net.py", file=sys.stderr)
        return 1
    network.build(network.NET_FILE)
    print(f"wrote {network.NET_FILE}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
