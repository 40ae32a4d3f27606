"""`sitl` console script: `sitl vehicle ...` (a MAVLink boat, sitl/vehicle.py) and `sitl profile NAME`.

Errors (bad argument, scenario or boat file, a port that cannot be opened) are one line on stderr and exit
code 2 (`companion.cliargs`)."""

from __future__ import annotations

import sys

from companion.cliargs import ArgParser, fail, os_error_text
from companion.config import ConfigError


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    ap = ArgParser(prog="sitl", description="usv-companion software-in-the-loop tools")
    sub = ap.add_subparsers(dest="command", required=True)
    from .vehicle import add_arguments

    pv = sub.add_parser("vehicle", help="a simulated boat behind an ArduPilot-Rover-like MAVLink endpoint")
    add_arguments(pv)
    sub.add_parser("profile", help="measure a boat profile by simulation (sitl profile NAME --help)",
                   add_help=False)
    prog = f"sitl {argv[0]}" if argv and argv[0] in ("vehicle", "profile") else "sitl"
    try:
        if argv and argv[0] == "profile":
            from .profile import main as profile_main

            return int(profile_main(argv[1:]) or 0)
        args = ap.parse_args(argv)
        from companion.links.endpoints import check_endpoint, parse_endpoint

        for url in args.out or ():  # a listening port another process holds: one line naming it, before the world
            check_endpoint(parse_endpoint(url), f"--out {url}")
        from .vehicle import run_vehicle

        return run_vehicle(args)
    except ConfigError as exc:  # a scenario / boat file (ScenarioError is a ConfigError)
        return fail(prog, exc)
    except OSError as exc:  # a port, device or output file that cannot be opened
        return fail(prog, os_error_text(exc))
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
