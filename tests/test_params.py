import math

import pytest

from falcon_twin import PRESETS, FalconParams


def test_presets_carry_the_documented_geometry():
    orig = FalconParams.preset("original")
    assert (orig.a, orig.b, orig.c, orig.d, orig.r, orig.pv0) == pytest.approx(
        (0.060, 0.103, 0.016, 0.012, 0.037, 0.023)
    )
    assert orig.s == pytest.approx(0.025)  # ERRATA E4
    assert orig.phi == pytest.approx((7 * math.pi / 12, -math.pi / 12, -9 * math.pi / 12))
    opt = FalconParams.preset("optimized")
    assert (opt.a, opt.b, opt.d, opt.r, opt.pv0) == pytest.approx((0.14, 0.14, 0.03, 0.09, 0.05))
    assert (opt.c, opt.s, opt.phi) == (orig.c, orig.s, orig.phi)
    nov = FalconParams.preset("novint")
    assert (nov.b, nov.c, nov.d, nov.r, nov.pv0) == pytest.approx(
        (0.1025, 0.01443, 0.01125, 0.040, 0.02309)
    )
    assert nov.encoder_counts_per_turn == 1280
    assert set(PRESETS) == {"original", "novint", "optimized"}


def test_keyword_construction_in_si_and_immutability():
    p = FalconParams(a=0.14, b=0.14, d=0.03, r=0.09, pv0=0.05)
    assert p.a == 0.14 and p.name == "custom"
    with pytest.raises(AttributeError):
        p.a = 1.0  # type: ignore[misc]
    assert p.m_p == pytest.approx(3 * p.m_b + p.m_c)  # eq 37
    assert p.replace(a=0.1).a == 0.1


@pytest.mark.parametrize(
    "kwargs, words",
    [
        ({"a": 0.0}, ["a", "positive", "0.0"]),
        ({"b": -0.1}, ["b", "positive", "-0.1"]),
        ({"d": float("nan")}, ["d", "finite", "nan"]),
        ({"phi": (0.0, 0.0, 1.0)}, ["phi", "repeated"]),
        ({"phi": (0.0, 2 * math.pi, 1.0)}, ["phi", "repeated"]),
        ({"phi": (0.0, 1.0)}, ["phi", "three"]),
        ({"theta1_range": (1.0, 0.0)}, ["theta1_range", "low < high"]),
        ({"c_d": -1.0}, ["c_d", "non-negative"]),
        ({"encoder_counts_per_turn": 12.5}, ["encoder_counts_per_turn", "integer"]),
    ],
)
def test_bad_values_name_the_field_and_value(kwargs, words):
    with pytest.raises(ValueError) as info:
        FalconParams(**kwargs)
    for w in words:
        assert w in str(info.value)


def test_unknown_preset_and_key():
    with pytest.raises(ValueError, match="unknown preset 'falcon'.*novint"):
        FalconParams.preset("falcon")
    with pytest.raises(ValueError, match="unknown parameter 'length_a'"):
        FalconParams.preset("original").replace(length_a=1.0)
    with pytest.raises(ValueError, match="unknown parameter 'bogus'"):
        FalconParams.from_toml("[geometry]\nbogus = 1\n")
    with pytest.raises(ValueError, match="unknown section"):
        FalconParams.from_toml("[stuff]\na = 1\n")


@pytest.mark.parametrize("name", sorted(PRESETS))
def test_toml_round_trip_in_mm_and_degrees(name, tmp_path):
    p = FalconParams.preset(name)
    path = p.save(tmp_path / f"{name}.toml")
    text = path.read_text()
    assert f"a = {p.a * 1e3!r}"[:8] in text  # millimetres
    assert "phi = [105.0, -15.0, -135.0]" in text  # degrees
    q = FalconParams.load(path)
    assert q == p and q.name == name


def test_toml_bad_values_name_the_field(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[geometry]\na = -60\n")
    with pytest.raises(ValueError, match=r"bad.toml: a must be positive"):
        FalconParams.load(bad)
    bad.write_text("[geometry]\na = 'long'\n")
    with pytest.raises(ValueError, match="a must be a number"):
        FalconParams.load(bad)
    bad.write_text("a = [\n")
    with pytest.raises(ValueError, match="not valid TOML"):
        FalconParams.load(bad)
