"""planck_bayes/studies/figures.py's Monte Carlo side (its plots are in
tests/test_plots.py)."""

import numpy as np
import pytest

from planck_bayes.studies.figures import bias_by_channel
from planck_bayes.studies.montecarlo import run_monte_carlo
from planck_bayes.config import Config

SHORT = Config().override(mission__start="2008-09-15", mission__n_rings=1500)


def _same(a, b):
    assert [r.keys() for r in a] == [r.keys() for r in b]
    for ra, rb in zip(a, b):
        for k in ra:
            if isinstance(ra[k], float):
                assert np.isclose(ra[k], rb[k], equal_nan=True, rtol=0, atol=0), k
            else:
                assert ra[k] == rb[k], k


@pytest.mark.filterwarnings("ignore:Mean of empty slice", "ignore:Degrees of freedom")
def test_bias_reuses_a_paper_method_monte_carlo():
    """Given the paper's-method Monte Carlo that Tables 3-5 ran, the rows
    are those of running it again (same seeds); another config's is refused."""
    kw = dict(realisations=2, max_workers=1, progress=False)
    mc = run_monte_carlo(SHORT, single_transit=False, **kw)
    _same(bias_by_channel(SHORT, paper_method=mc, **kw), bias_by_channel(SHORT, **kw))
    with pytest.raises(ValueError, match="another configuration"):
        bias_by_channel(SHORT.override(seed=1), paper_method=mc, **kw)
