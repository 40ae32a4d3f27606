"""`sitl` console script: `sitl vehicle ...` (a MAVLink boat, sitl/vehicle.py) and `sitl profile NAME`."""

from __future__ import annotations

import argparse
import sys


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    ap = argparse.ArgumentParser(prog="sitl", description="usv-companion software-in-the-loop tools")
    sub = ap.add_subparsers(dest="command", required=True)
    from .vehicle import add_arguments

    pv = sub.add_parser("vehicle", help="a simulated boat behind an ArduPilot-Rover-like MAVLink endpoint")
    add_arguments(pv)
    sub.add_parser("profile", help="measure a boat profile by simulation (sitl profile NAME --help)",
                   add_help=False)
    if argv and argv[0] == "profile":
        try:
            from .profile import main as profile_main
        except ImportError as exc:
            print(f"sitl profile: not available ({exc})", file=sys.stderr)
            return 2
        return int(profile_main(argv[1:]) or 0)
    args = ap.parse_args(argv)
    if args.command == "vehicle":
        from .vehicle import run_vehicle

        return run_vehicle(args)
    ap.error(f"unknown command {args.command}")  # pragma: no cover
    return 2


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
