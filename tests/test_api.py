"""The public API names resolve; unknown names do not."""

import pytest

import planck_bayes


def test_public_api():
    for name in planck_bayes.__all__:
        assert getattr(planck_bayes, name) is not None
    with pytest.raises(AttributeError):
        planck_bayes.not_a_thing
