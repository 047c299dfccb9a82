import pytest

from rgs_edge.config import load_config
from rgs_edge.config.loader import apply_overrides
from rgs_edge.errors import ConfigError


def test_overrides_on_a_built_config_equal_loading_them():
    base = load_config("cpu", ["mapper.budget.iterations=300"])
    got = apply_overrides(base, ["perception.detector=none", "mapper.enabled=true"])
    assert got == load_config("cpu", ["mapper.budget.iterations=300", "perception.detector=none",
                                      "mapper.enabled=true"])
    assert got.profile_name == "cpu" and base.perception.detector == "selfie"


def test_unknown_key_names_the_key():
    with pytest.raises(ConfigError, match="perception.nope"):
        apply_overrides(load_config("cpu"), ["perception.nope=1"])
