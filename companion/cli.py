"""`companion` command line: run | sim | bench | profile."""

from __future__ import annotations

import argparse
import sys

from companion.config import ConfigError


def _cmd_bench(args: argparse.Namespace, rest: list[str]) -> int:
    from companion import bench

    return bench.main(rest)


def _cmd_sim(args: argparse.Namespace, rest: list[str]) -> int:
    from companion import simcli

    return simcli.main(rest)


def _cmd_table2(args: argparse.Namespace, rest: list[str]) -> int:
    from companion.analysis import table2

    return table2.main(rest)


def _cmd_run(args: argparse.Namespace, rest: list[str]) -> int:
    from companion import daemon

    return daemon.main(rest)


def _cmd_replay(args: argparse.Namespace, rest: list[str]) -> int:
    from companion import replaycli

    return replaycli.main(rest)


def _cmd_report(args: argparse.Namespace, rest: list[str]) -> int:
    from companion import reportcli

    return reportcli.main(rest)


COMMANDS = {
    "run": (_cmd_run, "run the companion daemon against an autopilot (MAVLink) and AIS"),
    "sim": (_cmd_sim, "run a scenario in lockstep (or over MAVLink) and report encounters"),
    "bench": (_cmd_bench, "time avoidance and control ticks"),
    "report": (_cmd_report, "the encounter table, figures and an HTML page from a log (ours, any .tlog, DataFlash)"),
    "replay": (_cmd_replay, "replay a flight-recorder log through the pipeline (bit-exact check, what-if)"),
    "table2": (_cmd_table2, "the paper's Table 2: star scenario, all three methods, N encounters"),
}


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = argparse.ArgumentParser(
        prog="companion",
        description="usv-companion: AIS + COLREGS collision avoidance (TVO) and SPAE control for small USVs.",
        epilog="Run 'companion COMMAND --help' for the options of a command.",
    )
    parser.add_argument("command", choices=sorted(COMMANDS), help="; ".join(f"{k}: {v[1]}" for k, v in COMMANDS.items()))
    if not argv or argv[0] in ("-h", "--help"):
        parser.print_help()
        return 0 if argv else 2
    args, rest = parser.parse_known_args(argv[:1])
    rest = argv[1:]
    try:
        return COMMANDS[args.command][0](args, rest)
    except ConfigError as exc:
        print(f"companion {args.command}: configuration error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    raise SystemExit(main())
