"""The ``occ-cosim`` command line (SPEC section 12)."""

from __future__ import annotations

import argparse
import json
import sys

from occ_cosim import __version__
from occ_cosim.scenario import RandomFlowParams

RANDOM_DEFAULTS = RandomFlowParams()


class UsageError(ValueError):
    """Bad command-line input: printed as one line, exit status 2."""


def _scenario_cmd(args: argparse.Namespace) -> int:
    from occ_cosim.scenario import RandomFlowParams, make_scenario
    from occ_cosim.sumo_world import SumoWorld, start_pose

    flow = RandomFlowParams(ped_rate_per_s=args.ped_rate, oncoming_rate_per_s=args.oncoming_rate)
    scenario = make_scenario(args.name, seed=args.seed, flow_params=flow)
    if not args.describe:
        raise UsageError("scenario: nothing to do; pass --describe")
    with SumoWorld(scenario, start_pose()) as world:
        print(json.dumps(world.describe(), indent=2))
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="occ-cosim", description=__doc__)
    parser.add_argument("--version", action="version", version=f"occ-cosim {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("scenario", help="load a scenario into SUMO and print it as SUMO holds it (path frame)")
    p.add_argument("name", help="empty, hidden, exposed or random")
    p.add_argument("--describe", action="store_true", help="print the scenario read back from SUMO as JSON")
    p.add_argument("--seed", type=int, default=0, help="scenario seed (random family and SUMO's RNG)")
    p.add_argument("--ped-rate", type=float, default=RANDOM_DEFAULTS.ped_rate_per_s,
                   help="random family: crossing pedestrians per second from each sidewalk (Poisson)")
    p.add_argument("--oncoming-rate", type=float, default=RANDOM_DEFAULTS.oncoming_rate_per_s,
                   help="random family: oncoming cars per second (Poisson; 0 for none)")
    p.set_defaults(func=_scenario_cmd)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except (UsageError, ValueError) as exc:  # validation errors are one line naming the field and its range
        print(f"occ-cosim {args.command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
