"""Every shipped config validates (a stale key or value in configs/ is a bug), and the
scaled shell of configs/emb_thermal_buckling.toml keeps the thermal parameter it claims."""

import math
import tomllib
from pathlib import Path

import pytest

from dpdjax.commands.fit import load_fit_config
from dpdjax.config import load_config
from dpdjax.mechanics import shells
from dpdjax.membrane import MembraneParams

CONFIGS = sorted((Path(__file__).resolve().parents[1] / "configs").glob("*.toml"))


@pytest.mark.parametrize("path", CONFIGS, ids=[p.name for p in CONFIGS])
def test_shipped_config_validates(path):
    if "fit" in tomllib.loads(path.read_text()):    # a `dpdjax fit` config
        assert load_fit_config(path).fit.case
    else:
        assert load_config(path).run.steps > 0


def test_thermal_buckling_shell_keeps_the_table_s3_thermal_parameter():
    # k_BT sqrt(gamma) / kappa with gamma = E R^2 / kappa (the config's comment): kappa_b x s
    # and K_a, mu x s^3 leave it unchanged; the config prints the moduli to 9 digits, so
    # the parameter agrees to ~1e-8 relative (1e-7 allowed) and dp_c scales by s^2
    def thermal(params, radius=4.0):
        c = shells.shell_constants(params)
        return math.sqrt(c["E_2d"] * radius**2 / c["kappa"]) / c["kappa"]

    table = shells.emb_params()
    shell = load_config(CONFIGS[0].parent / "emb_thermal_buckling.toml").shell
    scaled = MembraneParams(area_modulus=shell.area_modulus, shear_modulus=shell.shear_modulus,
                            bending=shell.bending)
    s = shell.bending / table.bending
    assert s == pytest.approx(0.169, rel=1e-8)
    assert thermal(scaled) == pytest.approx(thermal(table), rel=1e-7)
    assert thermal(table) == pytest.approx(1.1302, rel=1e-4)
    assert (shells.classical_buckling_pressure(scaled, 4.0)
            == pytest.approx(s**2 * shells.classical_buckling_pressure(table, 4.0), rel=1e-7))
