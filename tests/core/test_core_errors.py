import pytest

from selvla.core.errors import UnknownNameError, check_name, closest_name


def test_check_name_accepts_a_valid_name():
    assert check_name("task", "wire_selection", ["battery_sorting", "wire_selection"]) == (
        "wire_selection"
    )


def test_check_name_suggests_the_closest_valid_name():
    with pytest.raises(UnknownNameError, match="did you mean 'battery_sorting'") as info:
        check_name("task", "batery_sorting", ["battery_sorting", "wire_selection"])
    assert "valid: battery_sorting, wire_selection" in str(info.value)
    assert isinstance(info.value, ValueError)


def test_closest_name_is_none_when_nothing_is_close():
    assert closest_name("zzz", ["battery_sorting"]) is None
