from dataclasses import dataclass, field
from typing import Literal

import numpy as np
import pytest

from pfmocap._config import from_dict, load_config, load_toml, override, to_dict, write_toml
from pfmocap.errors import ConfigError, ShapeError, check_array


@dataclass(frozen=True)
class Inner:
    scale: int = 1
    thresholds: tuple[float, ...] = (0.5, 0.7)


@dataclass(frozen=True)
class Outer:
    name: str = "x"
    mode: Literal["a", "b"] = "a"
    rate: float = 2.0
    limit: int | None = None
    inner: Inner = field(default_factory=Inner)


def test_override_nested_and_round_trip(tmp_path):
    cfg = override(Outer(), {"rate": 3, "inner": {"scale": 2}})
    assert cfg.rate == 3.0 and isinstance(cfg.rate, float) and cfg.inner.scale == 2
    assert cfg.inner.thresholds == (0.5, 0.7)
    path = tmp_path / "run.toml"
    write_toml(path, cfg, header="resolved config")
    assert path.read_text().startswith("# resolved config")
    assert load_config(Outer, path) == cfg
    assert from_dict(Outer, to_dict(cfg)) == cfg


@pytest.mark.parametrize("data, match", [
    ({"rat": 1.0}, "unknown key"),
    ({"rate": "fast"}, "expected a number"),
    ({"mode": "c"}, "not one of"),
    ({"inner": {"scale": 1.5}}, "inner.scale"),
    ({"inner": {"thresholds": [1, "x"]}}, r"thresholds\[1\]"),
])
def test_bad_values_name_the_key(data, match):
    with pytest.raises(ConfigError, match=match):
        override(Outer(), data)


def test_bad_toml_names_the_file(tmp_path):
    p = tmp_path / "bad.toml"
    p.write_text("rate = = 2")
    with pytest.raises(ConfigError, match="bad.toml"):
        load_toml(p)
    with pytest.raises(ConfigError, match="not found"):
        load_toml(tmp_path / "missing.toml")


def test_check_array_patterns():
    a = np.zeros((3, 4, 2))
    np.testing.assert_array_equal(check_array("a", a, (..., 2)), a)
    assert check_array("a", a, (3, None, 2), "f").shape == (3, 4, 2)
    with pytest.raises(ShapeError, match=r"a: expected shape \(3, N, 3\)"):
        check_array("a", a, (3, None, 3))
    with pytest.raises(ShapeError, match="dtype"):
        check_array("a", a, (..., 2), "iu")
