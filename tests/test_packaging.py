"""The wheel carries every subpackage and the models (the first README command installs it)."""

from pathlib import Path

import pytest

tomllib = pytest.importorskip("tomllib")  # Python >= 3.11

ROOT = Path(__file__).resolve().parents[1]


def test_every_subpackage_is_listed():
    cfg = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    listed = set(cfg["packages"])
    found = {
        ".".join(p.parent.relative_to(ROOT).parts)
        for p in (ROOT / "mppi_jax").rglob("__init__.py")
        if "__pycache__" not in p.parts
    }
    assert found <= listed, f"missing from pyproject's packages: {sorted(found - listed)}"
    assert "mppi_jax.models" in listed and cfg["package-dir"]["mppi_jax.models"] == "models"
    assert cfg["package-data"]["mppi_jax.models"] == ["*.xml"]
    assert (ROOT / "models" / "planar_leg.xml").is_file()
