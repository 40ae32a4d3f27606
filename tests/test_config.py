"""Method and boat configuration: Table 1 exactly, every parameter present, strict errors naming the key."""

from __future__ import annotations

import dataclasses
import math
import tomllib
import typing

import pytest

from companion.config import (
    CONFIG_DIR,
    BoatProfile,
    ConfigError,
    MethodConfig,
    build,
    load_boat,
    load_method,
)


def _raw(name: str) -> dict:
    with (CONFIG_DIR / f"{name}.toml").open("rb") as fh:
        return tomllib.load(fh)


def test_paper_toml_is_table_1():
    cfg = load_method("paper")
    t = cfg.tvo
    assert t.kappa_s == 20.0
    assert (t.lambda1, t.k1, t.rho1) == (1.0, 0.7, 2.0)
    assert math.isclose(t.b, math.pi / 6) and math.isclose(t.lambda2, math.pi / 6)
    assert (t.c_mps, t.k2) == (0.2, 2.0)
    d = cfg.differentiator
    assert (d.eps_psi_c, d.eps_u_c, d.eps_psi, d.eps_x, d.eps_y) == (0.1,) * 5
    assert (d.alpha, d.sigma1, d.sigma2, d.sigma3) == (0.6, 6.0, 12.0, 6.0)
    s = cfg.spae
    assert (s.t_u_s, s.k_u, s.t_psi_s, s.k_psi) == (2.0, 0.02, 2.0, 0.02)
    # d1 = r_R + r_o, d2 = 4 d1 (Table 1)
    assert cfg.risk.d1_extra_m == 0.0 and cfg.risk.d2_factor == 4.0 and cfg.risk.d2_min_m == 0.0
    assert cfg.control.dt_s == 0.01


@pytest.mark.parametrize("name", ["paper", "default"])
def test_method_files_hold_every_parameter(name):
    """No field of MethodConfig falls back to a code default: every one is written in the file."""
    raw = _raw(name)
    for section, cls in typing.get_type_hints(MethodConfig).items():
        if not dataclasses.is_dataclass(cls):
            continue
        missing = {f.name for f in dataclasses.fields(cls)} - set(raw[section])
        assert not missing, f"{name}.toml [{section}] lacks {sorted(missing)}"


def test_default_is_sea_scale():
    paper, sea = load_method("paper"), load_method("default")
    assert sea.tvo.kappa_s > paper.tvo.kappa_s
    assert sea.tvo.include_reported_speed and not paper.tvo.include_reported_speed
    assert sea.guidance.u_d_mps > paper.guidance.u_d_mps


@pytest.mark.parametrize("name", ["paper_usv", "otter"])
def test_boat_profiles_load(name):
    boat = load_boat(name)
    assert isinstance(boat, BoatProfile)
    assert boat.hull.m_u > boat.hull.mass_kg  # added mass adds
    assert boat.thrusters.max_forward_n > boat.thrusters.max_reverse_n > 0


def test_paper_usv_numbers():
    h = load_boat("paper_usv").hull
    assert h.mass_kg == 40.0 and h.iz_kgm2 == 12.8 and h.radius_m == 2.0


def _broken(mutate) -> dict:
    raw = _raw("paper")
    mutate(raw)
    return raw


@pytest.mark.parametrize(
    "mutate, key, what",
    [
        (lambda r: r["tvo"].update(kapa_s=20.0), "tvo.kapa_s", "unknown key"),
        (lambda r: r["tvo"].update(kappa_s="20"), "tvo.kappa_s", "expected a number"),
        (lambda r: r["tvo"].update(kappa_s=0.0), "tvo.kappa_s", "out of range"),
        (lambda r: r["tvo"].update(k1=1.5), "tvo.k1", "out of range"),
        (lambda r: r["tvo"].update(include_reported_speed=1), "tvo.include_reported_speed", "true or false"),
        (lambda r: r["risk"].pop("w_dcpa"), "risk.w_dcpa", "missing"),
        (lambda r: r["control"].update(dt_s=float("nan")), "control.dt_s", "finite"),
        (lambda r: r.update(spae=3), "spae", "expected a table"),
        (lambda r: r.update(extra={}), "extra", "unknown key"),
    ],
)
def test_bad_values_name_the_key(mutate, key, what):
    with pytest.raises(ConfigError) as exc:
        build(MethodConfig, _broken(mutate))
    msg = str(exc.value)
    assert msg.startswith(key + ":"), msg
    assert what in msg


def test_file_errors_name_the_file(tmp_path):
    bad = tmp_path / "broken.toml"
    bad.write_text("name = 'x'\n[tvo\n")
    with pytest.raises(ConfigError, match="broken.toml: not valid TOML"):
        load_method(bad)
    with pytest.raises(ConfigError, match="no such file"):
        load_method(tmp_path / "absent.toml")
    bad.write_text((CONFIG_DIR / "paper.toml").read_text().replace("k1 = 0.7", "k1 = -0.7"))
    with pytest.raises(ConfigError, match=r"broken.toml: tvo.k1: -0.7 out of range"):
        load_method(bad)


def test_configs_are_frozen():
    cfg = load_method("paper")
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.tvo.kappa_s = 1.0  # type: ignore[misc]
