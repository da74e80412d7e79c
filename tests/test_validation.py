"""validation: KEY=VALUE settings typed by a dataclass's defaults, with errors that name the
argument."""

import pytest

from kangaroo_mjx.region_rule import RegionRuleConfig
from kangaroo_mjx.validation import key_values


def test_values_take_the_type_of_the_field_default():
    kv = key_values(["n_angles=31", "path_clear_x_m=0.25", "keep_out_y_m=-1e-1"], "--rule",
                    RegionRuleConfig)
    assert kv == {"n_angles": 31, "path_clear_x_m": 0.25, "keep_out_y_m": -0.1}
    assert isinstance(kv["n_angles"], int) and isinstance(kv["path_clear_x_m"], float)
    assert RegionRuleConfig(**kv).path_clear_x_m == 0.25


@pytest.mark.parametrize("item, msg", [("bogus=1", "--rule: expected KEY=VALUE with KEY one of"),
                                       ("n_angles", "--rule: expected KEY=VALUE"),
                                       ("n_angles=2.5", "--rule n_angles: not an integer"),
                                       ("margin_m=wide", "--rule margin_m: not a number")])
def test_bad_items_name_the_argument(item, msg):
    with pytest.raises(ValueError, match=msg):
        key_values([item], "--rule", RegionRuleConfig)


def test_bools_take_only_bool_words():
    from kangaroo_mjx.controller import ControllerConfig

    for word, want in (("true", True), ("Yes", True), ("1", True), ("FALSE", False),
                       ("no", False), ("0", False)):
        assert key_values([f"gate_theta={word}"], "--controller", ControllerConfig) == {
            "gate_theta": want}
    with pytest.raises(ValueError, match="--controller gate_theta: not a bool"):
        key_values(["gate_theta=maybe"], "--controller", ControllerConfig)
