"""Table S1 and Table S3 reproduced from physical inputs (dpdjax.units)."""

import math

import pytest

from dpdjax import units

# Table S3, model column, exactly as printed (the string fixes the printed precision).
TABLE_S3_GV = {
    "height": "14.3", "cone_height": "2.1", "diameter": "4", "thickness": "0.057",
    "shell_density": "3.97", "gas_density": "1.12e-2", "young_t_3d": "1.04e7",
    "young_l_3d": "4.14e7", "poisson_lt": "0.3", "area_modulus": "3.11e4",
    "shear_modulus": "1.67e4", "longitudinal_shear": "1.67e4",
    "anisotropic_stiffness": "1.43e5", "bending": "16.14",
}
TABLE_S3_EMB = {
    "radius": "4", "thickness": "0.06", "shell_density": "3.31", "gas_density": "3.89e-3",
    "young_3d": "9.96e8", "poisson": "0.5", "area_modulus": "4.42e5",
    "shear_modulus": "1.47e5", "bending": "204.3",
}
# Table S3, physical column of the derived 2D quantities (already x f_scale).
TABLE_S3_GV_SI = {"area_modulus": "1.05e-1", "shear_modulus": "5.66e-2",
                  "longitudinal_shear": "5.66e-2", "anisotropic_stiffness": "4.85e-1",
                  "bending": "6.68e-20"}
TABLE_S3_EMB_SI = {"area_modulus": "2.93e-2", "shear_modulus": "9.77e-3",
                   "bending": "8.46e-19"}


def _printed_digits(text: str) -> int:
    """Significant digits of a printed number, e.g. '3.11e4' -> 3, '0.057' -> 2, '4' -> 1."""
    mantissa = text.lower().split("e")[0].replace("-", "").replace(".", "").lstrip("0")
    return max(len(mantissa), 1)


def _round_sig(value: float, digits: int) -> float:
    if value == 0:
        return 0.0
    return round(value, digits - 1 - math.floor(math.log10(abs(value))))


def _assert_printed(value, text, label):
    # Tolerance: the table's own printed precision. Our value, rounded to as many
    # significant digits as the table prints, must equal the printed number.
    digits = _printed_digits(text)
    assert _round_sig(value, digits) == pytest.approx(float(text), rel=1e-12), (
        f"{label}: derived {value:.6g} rounds to {_round_sig(value, digits)}, table {text}")


@pytest.mark.parametrize("key", sorted(TABLE_S3_GV))
def test_table_s3_gv_model_column(key):
    _assert_printed(units.gv_parameters()[key].model, TABLE_S3_GV[key], f"GV {key}")


@pytest.mark.parametrize("key", sorted(TABLE_S3_EMB))
def test_table_s3_emb_model_column(key):
    _assert_printed(units.emb_parameters()[key].model, TABLE_S3_EMB[key], f"EMB {key}")


def test_table_s3_physical_column_of_derived_moduli():
    for table, params in ((TABLE_S3_GV_SI, units.gv_parameters()),
                          (TABLE_S3_EMB_SI, units.emb_parameters())):
        for key, text in table.items():
            _assert_printed(params[key].si, text, f"SI {key}")


@pytest.mark.parametrize("unit_set, mass, time", [
    (units.EMB_UNITS, "5.19e-18", "8.85e-6"), (units.GV_UNITS, "1.42e-20", "6.49e-8")])
def test_table_s1_scales(unit_set, mass, time):
    # The mass scale is derived (water per bead at number density 3), not copied.
    _assert_printed(unit_set.mass, mass, "mass scale")
    _assert_printed(unit_set.time, time, "time scale")
    assert unit_set.energy == pytest.approx(units.PAPER_BOLTZMANN * 300.0, rel=1e-15)
    assert unit_set.time == pytest.approx(
        unit_set.length * math.sqrt(unit_set.mass / unit_set.energy), rel=1e-15)


@pytest.mark.parametrize("unit", sorted(units.DIMENSIONS))
def test_conversion_round_trip(unit):
    # Conversion is one multiplication and one division: exact to a few ulp.
    for u in (units.EMB_UNITS, units.GV_UNITS):
        assert u.to_si(u.to_model(1.2345, unit), unit) == pytest.approx(1.2345, rel=1e-14)


def test_conversion_known_values():
    u = units.GV_UNITS
    assert u.to_model(35e-9, "m") == pytest.approx(1.0, rel=1e-15)
    assert u.to_model(u.energy, "J") == pytest.approx(1.0, rel=1e-15)
    # pressure unit k_BT0/r_c^3 in Pa
    assert u.to_si(1.0, "Pa") == pytest.approx(u.energy / u.length**3, rel=1e-14)
    # viscosity from its dimension (m/(r_c tau))
    assert u.to_si(1.0, "Pa s") == pytest.approx(u.mass / (u.length * u.time), rel=1e-14)


def test_codata_boltzmann_changes_energy_scale_only_slightly():
    exact = units.UnitSet("GV", length=35e-9, f_scale=0.079,
                          boltzmann=units.CODATA_BOLTZMANN)
    params = units.gv_parameters(units=exact)
    # The documented reason for PAPER_BOLTZMANN: with CODATA k_B, kappa_C prints 16.13.
    assert _round_sig(params["bending"].model, 4) == 16.13
    assert abs(exact.energy / units.GV_UNITS.energy - 1) < 1e-3


def test_bad_inputs_raise():
    with pytest.raises(ValueError, match="UnitSet.length"):
        units.UnitSet("bad", length=-1.0, f_scale=0.1)
    with pytest.raises(ValueError, match="unknown unit"):
        units.GV_UNITS.to_model(1.0, "furlong")
    with pytest.raises(ValueError, match="allowed: 'gv', 'emb'"):
        units.derive_parameters("rbc")
