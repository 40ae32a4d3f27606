"""Measure a boat profile by simulation: top speed, surge response, turning circle, yaw rate/acceleration.

``profile_report(profile) -> dict`` runs the SimBoat open loop (no controller) through three manoeuvres:

1. full ahead from rest (both commands 1): top speed, 63 % surge rise time, peak surge acceleration;
   the analytical top speed solves X = −X_u u − X_uu u|u| with X = 2·max_forward;
2. spin from rest (left 1, right −1): steady and peak yaw rate, peak yaw acceleration;
3. turn from top speed with the starboard thruster stopped (left 1, right 0), and a hard turn
   (left 1, right −1): steady yaw rate, speed and turning diameter D = 2·U/|r| (U over ground).

The profile's ``limits`` are meant to be set from these numbers (see the comments in config/boats/).
``main(argv)`` prints the report for a profile name or path (CLI: ``sitl profile NAME``).
"""

from __future__ import annotations

import math

from companion.config import BoatProfile, load_boat

from .plant import SimBoat

DT = 0.01  # s, simulation step of the measurements


def top_speed_analytic(profile: BoatProfile) -> float:
    """u solving 2·T_max = −X_u u − X_uu u² (straight line, both thrusters full ahead)."""
    h = profile.hull
    x = 2.0 * profile.thrusters.max_forward_n
    a, b = -h.x_uu, -h.x_u
    if a <= 0.0:
        return x / b
    return (-b + math.sqrt(b * b + 4.0 * a * x)) / (2.0 * a)


def _run(boat: SimBoat, cl: float, cr: float, seconds: float):
    """Hold commands; returns lists of (u, r, |v_ground|) per step and peak u̇, ṙ."""
    n = round(seconds / DT)
    us, rs, vs = [], [], []
    peak_udot = peak_rdot = 0.0
    for _ in range(n):
        boat.step(cl, cr, DT)
        nd = boat.plant.nu_dot
        peak_udot = max(peak_udot, abs(float(nd[0])))
        peak_rdot = max(peak_rdot, abs(float(nd[2])))
        us.append(boat.u)
        rs.append(boat.r)
        v = boat.v_ground
        vs.append(math.hypot(v[0], v[1]))
    return us, rs, vs, peak_udot, peak_rdot


def _turn(profile: BoatProfile, u0: float, cl: float, cr: float, seconds: float) -> dict:
    boat = SimBoat(profile, nu0=(u0, 0.0, 0.0))
    boat.thrusters.n[:] = profile.thrusters.n_max_rps  # already at full ahead
    us, rs, vs, _, _ = _run(boat, cl, cr, seconds)
    r, sp = rs[-1], vs[-1]
    return {
        "yaw_rate_rps": r,
        "speed_mps": sp,
        "surge_mps": us[-1],
        "diameter_m": 2.0 * sp / abs(r) if abs(r) > 1e-9 else math.inf,
    }


def profile_report(profile: BoatProfile, seconds: float = 60.0) -> dict:
    """Simulated manoeuvring numbers of a profile (SI units), with the profile's limits for comparison."""
    boat = SimBoat(profile)
    us, _, _, peak_udot, _ = _run(boat, 1.0, 1.0, seconds)
    top = us[-1]
    rise = next((i + 1) * DT for i, u in enumerate(us) if u >= (1.0 - math.exp(-1.0)) * top)
    spin = SimBoat(profile)
    _, rs, _, _, peak_rdot = _run(spin, 1.0, -1.0, seconds)
    turn = _turn(profile, top, 1.0, 0.0, seconds)
    hard = _turn(profile, top, 1.0, -1.0, seconds)
    lim = profile.limits
    return {
        "name": profile.name,
        "top_speed_mps": top,
        "top_speed_analytic_mps": top_speed_analytic(profile),
        "surge_rise_63_s": rise,
        "peak_surge_acc_mps2": peak_udot,
        "spin_yaw_rate_rps": abs(rs[-1]),
        "peak_yaw_acc_rps2": peak_rdot,
        "turn_yaw_rate_rps": abs(turn["yaw_rate_rps"]),
        "turn_speed_mps": turn["speed_mps"],
        "turning_diameter_m": turn["diameter_m"],
        "hard_turn_yaw_rate_rps": abs(hard["yaw_rate_rps"]),
        "hard_turn_speed_mps": hard["speed_mps"],
        "hard_turning_diameter_m": hard["diameter_m"],
        "limits": {
            "top_speed_mps": lim.top_speed_mps,
            "max_yaw_rate_rps": lim.max_yaw_rate_rps,
            "max_yaw_acc_rps2": lim.max_yaw_acc_rps2,
            "max_surge_acc_mps2": lim.max_surge_acc_mps2,
        },
    }


def format_report(rep: dict) -> str:
    lines = [f"profile {rep['name']}"]
    for k, v in rep.items():
        if k in ("name", "limits"):
            continue
        lines.append(f"  {k:28s} {v:10.3f}")
    lines.append("  limits (profile):")
    for k, v in rep["limits"].items():
        lines.append(f"    {k:26s} {v:10.3f}")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    from companion.cliargs import ArgParser, positive_float

    ap = ArgParser(prog="sitl profile", description="Measure a boat profile by simulation.")
    ap.add_argument("profile", help="profile name (config/boats/NAME.toml) or path")
    ap.add_argument("--seconds", type=positive_float, default=60.0, help="length of each manoeuvre, s")
    args = ap.parse_args(argv)
    print(format_report(profile_report(load_boat(args.profile), args.seconds)))
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
