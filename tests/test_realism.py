"""The [sensing] settings: a value that is not a number is a one-line typed error."""

import pytest

from visadapt.errors import InputError
from visadapt.experiments.realism import sensor_model


@pytest.mark.parametrize("key, value", [("noise_px", "abc"), ("noise_px", True),
                                        ("dropout", "abc"), ("dropout", [0.1]),
                                        ("velocity_filter", "declared")])
def test_a_setting_that_is_not_a_number_is_named(key, value):
    with pytest.raises(InputError, match=f"^{key} must be .*got {value!r}$".replace("[", r"\[")
                       .replace("]", r"\]")):
        sensor_model(**{key: value})


def test_numbers_given_as_integers_are_accepted():
    model = sensor_model(noise_px=1, dropout=0, velocity_filter=1)
    assert model is not None and model.noise_px == 1.0
