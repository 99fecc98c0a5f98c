import math

import pytest

from msm import Material, materials


def test_library_has_the_named_entries_with_their_numbers():
    a = materials.get("apple")
    assert (a.youngs_modulus, a.poisson_ratio, a.density, a.friction) == (4.66e6, 0.31, 801.0, 0.35)
    assert 0.4 <= a.restitution <= 0.7 and a.bruise_susceptibility > 0
    r = materials.get("rubber_adrub")
    assert (r.youngs_modulus, r.poisson_ratio, r.friction) == (3.0e6, 0.31, 0.5)
    s = materials.get("steel")
    assert (s.youngs_modulus, s.poisson_ratio, s.density) == (210e9, 0.3, 7850.0)
    assert "Gibson" in materials.get("foam_pad").source


def test_pair_effective_modulus_and_overrides():
    p = materials.pair("apple", "steel")
    expect = 1 / ((1 - 0.31 ** 2) / 4.66e6 + (1 - 0.3 ** 2) / 210e9)
    assert p.effective_modulus == pytest.approx(expect, rel=1e-12)
    assert p.restitution == pytest.approx(0.6, abs=1e-4)       # the apple deforms, the steel not
    rigid = materials.pair("apple", "rigid")
    assert rigid.effective_modulus == pytest.approx(4.66e6 / (1 - 0.31 ** 2))
    assert rigid.restitution == 0.6 and rigid.friction == 0.35
    same = materials.pair("apple", "apple")
    assert same.effective_modulus == pytest.approx(4.66e6 / (1 - 0.31 ** 2) / 2)
    o = materials.pair("apple", "steel", restitution=0.45, friction=0.2)
    assert (o.restitution, o.friction) == (0.45, 0.2)


@pytest.mark.parametrize("kw, word", [
    (dict(youngs_modulus=-1.0), "Young"), (dict(poisson_ratio=0.6), "Poisson"),
    (dict(restitution=1.5), "restitution"), (dict(density=0.0), "density")])
def test_bad_material_numbers_are_refused(kw, word):
    base = dict(name="x", youngs_modulus=1e6, poisson_ratio=0.3, density=1000.0)
    base.update(kw)
    with pytest.raises(ValueError, match=word):
        Material(**base)


def test_two_rigid_materials_cannot_touch():
    with pytest.raises(ValueError, match="rigid"):
        materials.pair("rigid", "rigid")
    with pytest.raises(ValueError, match="unknown material"):
        materials.get("cheese")
    assert math.isinf(materials.get("rigid").youngs_modulus)
